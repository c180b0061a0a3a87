#!/usr/bin/env bash
# All of envlight's tests: formatting, lints, unit/integration tests (release build: the oracles run
# real convolutions), and the wasm32 build of the core crates. Installs what it needs if missing.
set -euo pipefail
cd "$(dirname "$0")"
source scripts/ensure-tools.sh --wasm --gpu
# With lavapipe installed the GPU tests must run: a missing adapter is then a failure, not a skip.
if ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1; then export ENVLIGHT_REQUIRE_GPU=1; fi
export PATH="$HOME/.cargo/bin:$PATH"
# Each step's wall time, printed as it ends and as a table at the end (CI's budget is 30 min).
t_last=0
times=()
lap() { times+=("$(printf '%5d s  %s' $((SECONDS - t_last)) "$1")"); t_last=$SECONDS; }
echo "== cargo fmt --check"
cargo fmt --all -- --check
lap "tools + fmt"
echo "== cargo clippy --all-targets -- -D warnings"
cargo clippy --workspace --all-targets -- -D warnings
lap clippy
echo "== cargo test --workspace --release"
cargo test --workspace --release
lap "cargo test --release (build + run)"
echo "== Khronos ktx2check on every KTX2 variant envlight writes (scripts/ktx2-validate/ktx2check.sh)"
bash scripts/ktx2-validate/ktx2check.sh
lap "ktx2check (KTX2 validation)"
echo "== fuzzing: every parser 5 s under libFuzzer (scripts/fuzz.sh; a crash, panic, OOM or timeout fails)"
bash scripts/fuzz.sh "${ENVLIGHT_FUZZ_SECONDS:-5}"
lap "fuzzing (build + run)"
echo "== the GPU tests again on wgpu's GL back end (Mesa llvmpipe through EGL; skipped loudly if absent)"
# The test binaries the workspace build just made, run again: \`cargo test -p envlight-gpu\` resolves
# features for that package alone and rebuilt envlight-gpu and its dependants (most of this step's
# 163 s in CI).
gpu_tests=$(cargo test --release --workspace --no-run --message-format=json 2>/dev/null | python3 -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and "/envlight-gpu#" in m["package_id"]:
        print(m["executable"])')
[ -n "$gpu_tests" ] || { echo "no envlight-gpu test binaries found" >&2; exit 1; }
for t in $gpu_tests; do (cd crates/envlight-gpu && WGPU_BACKEND=gl ENVLIGHT_REQUIRE_GPU=0 "$t"); done
lap "GPU tests on GL"
echo "== wasm32-unknown-unknown build of envlight-core, envlight-convolve, envlight-capture and envlight-render (no I/O, no threads)"
if rustup target list --installed 2>/dev/null | grep -q '^wasm32-unknown-unknown$'; then
  cargo build --target wasm32-unknown-unknown -p envlight-core -p envlight-convolve -p envlight-capture -p envlight-render --no-default-features
  cargo build --target wasm32-unknown-unknown -p envlight-capture --no-default-features --features drift
  echo "== wasm32-unknown-unknown build of envlight-gpu with wgpu's WebGPU and WebGL2 back ends"
  cargo build --profile web --target wasm32-unknown-unknown -p envlight-gpu --no-default-features --features web
  echo "== clippy -D warnings on the wasm32 code (envlight-gpu's web module, envlight-wasm's bindings)"
  cargo clippy --profile web --target wasm32-unknown-unknown -p envlight-wasm -p envlight-gpu --no-default-features --features envlight-gpu/web -- -D warnings
  lap "wasm32 builds + clippy"
else
  echo "wasm32-unknown-unknown target unavailable (no rustup): wasm build check FAILED" >&2
  exit 1
fi
echo "== web app: wasm package, Vite build, browser tests in headless Chromium (WebGL2 and WebGPU on SwiftShader)"
bash web/test.sh
lap "web app (wasm, build, browser tests)"
echo "== python: envlight wheel (maturin, abi3) into .venv-py, pytest: bindings vs the CLI, envlight.batch on a local Ray"
bash crates/envlight-py/test.sh
lap "python (wheel, pytest)"
printf '%s\n' "== time per step" "${times[@]}" "$(printf '%5d s  total' "$SECONDS")"
echo "== all tests passed"
