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
# wasm SIMD (simd128) comes from .cargo/config.toml, shared with ./test.sh's wasm32 builds.
cargo build --profile web --target wasm32-unknown-unknown -p envlight-wasm --manifest-path "$root/Cargo.toml"
wasm-bindgen --target web --out-dir "$here/src/pkg" \
  "$root/target/wasm32-unknown-unknown/web/envlight_wasm.wasm"
mkdir -p "$here/public/hdri"
cp "$root"/fixtures/hdri/*.exr "$here/public/hdri/"
mkdir -p "$here/public/models"
cp "$root"/fixtures/meshes/dragon_vrip_res4.ply.gz "$here/public/models/"
ls -l "$here/src/pkg/"*.wasm | awk '{printf "envlight: wasm package %s: %.1f MB\n", $9, $5/1e6}'
