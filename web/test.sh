#!/usr/bin/env bash
# The web app's tests: installs Debian's Chromium and the npm packages if missing, builds the wasm
# package and the static app, and runs tests/browser.mjs against a release build of the CLI.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
if ! command -v chromium >/dev/null 2>&1; then
  echo "envlight: installing Debian's chromium for the browser tests" >&2
  { apt-get install -y -qq chromium || { apt-get update -qq && apt-get install -y -qq chromium; }; } >/dev/null
fi
export PATH="$HOME/.cargo/bin:$PATH"
cargo build --release --quiet --manifest-path "$here/../Cargo.toml" -p envlight-cli
cd "$here"
[ -d node_modules ] || npm ci --no-audit --no-fund
bash build-wasm.sh
npx vite build --logLevel warn
node tests/browser.mjs
