#!/usr/bin/env bash
# Builds the wasm package the app loads (crates/envlight-wasm → src/pkg) and copies the bundled
# HDRI into public/. Installs the wasm32 target and a wasm-bindgen CLI matching the crate if missing.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$here/.."
source "$root/scripts/ensure-tools.sh" --wasm
export PATH="$HOME/.cargo/bin:$PATH"
want=$(grep -A1 '^name = "wasm-bindgen"$' "$root/Cargo.lock" | sed -n 's/^version = "\(.*\)"/\1/p' | head -1)
have=$(wasm-bindgen --version 2>/dev/null | awk '{print $2}' || true)
if [ "$have" != "$want" ]; then
  echo "envlight: installing wasm-bindgen-cli $want (must match the wasm-bindgen crate)" >&2
  cargo install wasm-bindgen-cli --version "$want" >&2
fi
# With wasm SIMD (simd128): the kernels' 8-lane loops and the fast method's sums vectorise, 1.2–1.6×
# faster in the CPU worker on this VM; every browser the app runs on has it (Chrome 91, Safari
# 16.4, Firefox 89). In its own target folder, so these flags never rebuild ./test.sh's plain
# wasm32 builds in target/ (and they never rebuild these).
export CARGO_TARGET_DIR="$root/target/web-simd"
export CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUSTFLAGS="-C target-feature=+simd128"
cargo build --profile web --target wasm32-unknown-unknown -p envlight-wasm --manifest-path "$root/Cargo.toml"
wasm-bindgen --target web --out-dir "$here/src/pkg" \
  "$CARGO_TARGET_DIR/wasm32-unknown-unknown/web/envlight_wasm.wasm"
mkdir -p "$here/public/hdri"
cp "$root"/fixtures/hdri/*.exr "$here/public/hdri/"
mkdir -p "$here/public/models"
cp "$root"/fixtures/meshes/dragon_vrip_res4.ply.gz "$here/public/models/"
ls -l "$here/src/pkg/"*.wasm | awk '{printf "envlight: wasm package %s: %.1f MB\n", $9, $5/1e6}'
