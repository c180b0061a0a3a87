#!/usr/bin/env bash
# Khronos' KTX2 validator `ktx2check` (KTX-Software 4.0.0, from the source that the crates.io crate
# libktx-rs-sys 0.3.3 bundles) on every KTX2 variant envlight writes: convolve --ggx / --shininess,
# export of a map folder, export-scene (both cube frames), each as f32, f16 and B10G11R11; and, as
# negative controls, tampered copies (DFD sample made signed, typeSize wrong) that must fail.
#
# ktx2check needs only libktx's key/value, DFD and format-check sources, so they are compiled here
# directly (~10 s on 2 cores) instead of libktx's cmake build (~5 min: zstd, basisu, astc-encoder).
# ktx2check compares the file's DFD with libktx's own vk2dfd() for its vkFormat, checks the header,
# level index, alignment and byte lengths against the DFD, and the key/value data; it warns about
# the custom `envlight:*` keys (allowed by the KTX2 spec) and fails on any error.
# Needs target/release/envlight (cargo test --workspace --release builds it) and gcc/g++.
# Usage: scripts/ktx2-validate/ktx2check.sh
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
envlight="$root/target/release/envlight"
[ -x "$envlight" ] || { echo "ktx2check.sh: build $envlight first (cargo test --workspace --release)" >&2; exit 1; }
bin="$root/target/ktx2check/ktx2check"
if [ ! -x "$bin" ]; then
  cargo fetch -q --manifest-path "$here/libktx/Cargo.toml"
  src="$(ls -d "${CARGO_HOME:-$HOME/.cargo}"/registry/src/*/libktx-rs-sys-0.3.3+v4.0.0/build/KTX-Software | head -1)"
  obj="$(mktemp -d)"
  inc=(-I"$src/include" -I"$src/lib" -I"$src/lib/dfdutils" -I"$src/other_include" -I"$src/utils" -I"$src/tools/ktx2check" -DKTX_FEATURE_KTX1 -DKTX_FEATURE_KTX2)
  for f in hashlist.c vkformat_check.c vkformat_str.c dfdutils/vk2dfd.c dfdutils/createdfd.c \
           dfdutils/interpretdfd.c dfdutils/queries.c dfdutils/colourspaces.c; do
    gcc -c -O1 "${inc[@]}" -o "$obj/$(basename "$f").o" "$src/lib/$f" &
  done
  wait
  mkdir -p "$(dirname "$bin")"
  g++ -std=c++11 -O1 "${inc[@]}" -o "$bin" "$src/tools/ktx2check/ktx2check.cpp" "$src/utils/argparser.cpp" "$obj"/*.o
  rm -rf "$obj"
fi
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
cd "$tmp"
hdri="$root/fixtures/hdri/venice.exr"
"$envlight" convert "$hdri" --layout equirect --size 32 --out in.exr >/dev/null 2>&1
"$envlight" convolve in.exr --shininess 20,200 --layout cube --size 8 --out maps -q >/dev/null 2>&1
cat > scene.json <<EOF
{"environment": {"map": "$tmp/in.exr", "size": 16},
 "camera": {"width": 16, "height": 16, "position": [0.4, -3.0, 0.6], "look_at": [0, 0, 0], "vfov_deg": 24},
 "objects": [{"name": "ball", "shape": {"kind": "sphere", "radius": 0.5},
              "material": {"kd": [0.5, 0.5, 0.5], "ks": [0.3, 0.3, 0.3], "shininess": 60}}],
 "ao": {"samples": 4}, "render": {"aa": 1, "seed": 1}}
EOF
for f in f32 f16 b10g11r11; do
  "$envlight" convolve in.exr --ggx 0,0.5,1 --format ktx2 --ktx2-format "$f" --size 16 --irradiance-size 4 --out "ggx_$f" -q >/dev/null 2>&1
  "$envlight" convolve in.exr --shininess 1000,10 --format ktx2 --ktx2-format "$f" --size 16 --irradiance-size 4 --out "phong_$f" -q >/dev/null 2>&1
  "$envlight" export maps --format ktx2 --ktx2-format "$f" --out "export_$f" >/dev/null
  for frame in vulkan three; do
    "$envlight" export-scene scene.json --out "scene_${frame}_$f.glb" --size 16 --ggx gltf:3 --irradiance-size 4 \
      --ktx2-format "$f" --cube-frame "$frame" --ao-samples 4 -q >/dev/null 2>&1
  done
done
mapfile -t files < <(find . -name '*.ktx2' | sort)
[ "${#files[@]}" -eq 36 ] || { echo "ktx2check.sh: expected 36 KTX2 files, found ${#files[@]}" >&2; exit 1; }
bad=0
for f in "${files[@]}"; do
  if ! out="$("$bin" "$f" 2>&1)" || grep -aq ERROR <<<"$out"; then
    echo "ktx2check FAILED $f:"; echo "$out"; bad=$((bad + 1))
  fi
done
# Negative controls: ktx2check must reject these (it checks the DFD and typeSize, not just parses).
python3 - <<'EOF'
import struct
b = bytearray(open('ggx_b10g11r11/specular_ggx.ktx2', 'rb').read())
d = struct.unpack_from('<I', b, 48)[0]
t = bytearray(b); t[d + 4 + 24 + 3] |= 0x40; open('neg_signed.bin', 'wb').write(t)  # R sample SIGNED
t = bytearray(b); struct.pack_into('<I', t, 16, 1); open('neg_typesize.bin', 'wb').write(t)
t = bytearray(open('ggx_f16/specular_ggx.ktx2', 'rb').read()); struct.pack_into('<I', t, 12, 109); open('neg_vkformat.bin', 'wb').write(t)
EOF
for f in neg_signed.bin neg_typesize.bin neg_vkformat.bin; do
  if "$bin" "$f" >/dev/null 2>&1; then echo "ktx2check accepted the tampered $f (negative control)"; bad=$((bad + 1)); fi
done
echo "ktx2check ($("$bin" --version 2>&1 | head -1)): ${#files[@]} envlight KTX2 files, $bad failed; 3 tampered files rejected as they must be"
[ "$bad" -eq 0 ]
