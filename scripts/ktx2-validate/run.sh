#!/usr/bin/env bash
# Validates KTX2 files with two independent readers: Khronos libktx 4.0 (ktxTexture2_CreateFromMemory,
# then every level/face image compared with the file's bytes) and npm ktx-parse 2.0 (header, DFD,
# key/value entries, DFD samples per format). Not part of ./test.sh: the libktx build alone takes
# ~5 minutes; ktx2check.sh beside this runs Khronos' ktx2check validator, built in ~10 s.
# Usage: scripts/ktx2-validate/run.sh FILE.ktx2 …
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
work="${ENVLIGHT_KTX_CHECK_DIR:-/tmp/envlight-ktx-check}"
mkdir -p "$work/node"
cp "$here/check.mjs" "$work/node/"
[ -d "$work/node/node_modules/ktx-parse" ] || (cd "$work/node" && npm install --silent --no-save ktx-parse@2.0.0 >/dev/null)
CARGO_TARGET_DIR="$work/target" cargo build --release -q --manifest-path "$here/libktx/Cargo.toml"
"$work/target/release/envlight-libktx-check" "$@"
node "$work/node/check.mjs" "$@"
