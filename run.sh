#!/usr/bin/env bash
# The main job on the embedded default: convolves the bundled "venice" HDRI into an irradiance map and
# five Phong maps, then scans it with a simulated phone (§3.1), reconstructs and convolves the scan,
# and writes maps, a contact sheet and a truth | reconstruction | error comparison to ./envlight-demo
# (or the next free ./envlight-demo-N). Extra arguments go to `envlight` (e.g. `./run.sh convolve IN --out DIR`).
# `./run.sh web [PORT]` builds the web app and serves it (see the README for opening it on a phone).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
source "$here/scripts/ensure-tools.sh"
export PATH="$HOME/.cargo/bin:$PATH"
if [ "${1:-}" = "web" ]; then
  port="${2:-4173}"
  cd "$here/web"
  [ -d node_modules ] || npm ci --no-audit --no-fund
  bash build-wasm.sh
  npx vite build --logLevel warn
  echo "envlight: serving web/dist on http://localhost:$port (all interfaces; Ctrl-C stops)"
  exec bash "$here/web/serve.sh" "$port"
fi
cargo build --release --quiet --manifest-path "$here/Cargo.toml" -p envlight-cli
exec "$here/target/release/envlight" "$@"
