#!/usr/bin/env bash
# The web app's tests: installs Debian's Chromium, the npm packages and (in target/flip-venv)
# NVIDIA's FLIP evaluator if missing, type-checks the TypeScript, builds the wasm package and the
# static app, and runs tests/browser.mjs against a release build of the CLI.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
if ! command -v chromium >/dev/null 2>&1; then
  echo "envlight: installing Debian's chromium for the browser tests" >&2
  { apt-get install -y -qq chromium || { apt-get update -qq && apt-get install -y -qq chromium; }; } >/dev/null
fi
export PATH="$HOME/.cargo/bin:$PATH"
# Wall time per step, printed as each ends and as a table at the end (tests/browser.mjs prints its
# own phases).
t_last=$SECONDS
times=()
lap() { times+=("$(printf '%5d s  %s' $((SECONDS - t_last)) "$1")"); echo "envlight web: ${times[-1]}" >&2; t_last=$SECONDS; }
# The release CLI, built as ./test.sh's `cargo test --workspace --release` builds it (features
# unified over the workspace and its dev-dependencies; the calibrate test, one small file, is the
# only extra target): a plain `cargo build -p envlight-cli` resolves other features (bitflags,
# syn, matrixmultiply), so in a clean CI clone it built the CLI's whole dependency tree twice.
cargo test --release --workspace --no-run --quiet --manifest-path "$here/../Cargo.toml" --test calibrate
lap "release CLI"
cd "$here"
[ -d node_modules/typescript ] && [ -d node_modules/three ] || npm ci --no-audit --no-fund
venv="$here/../target/flip-venv"
if ! "$venv/bin/python" -c 'import flip_evaluator, numpy, PIL' 2>/dev/null; then
  echo "envlight: installing flip-evaluator (NVIDIA's FLIP), numpy and pillow into target/flip-venv" >&2
  python3 -m venv "$venv" 2>/dev/null || { apt-get install -y -qq python3-venv >/dev/null && python3 -m venv "$venv"; }
  "$venv/bin/pip" install -q flip-evaluator==1.7 numpy==2.4.6 pillow==13.0.0
fi
lap "npm packages, FLIP venv"
bash build-wasm.sh
lap "wasm package"
npx tsc -p .
npx vite build --logLevel warn
lap "tsc + vite build"
FLIP_PYTHON="$venv/bin/python" node tests/browser.mjs
lap "browser tests (tests/browser.mjs)"
node tests/sh_three.mjs
node tests/ktx2_three.mjs
lap "three.js checks (sh_three, ktx2_three)"
printf '%s\n' "== web/test.sh, time per step" "${times[@]}" "$(printf '%5d s  total' "$SECONDS")"
