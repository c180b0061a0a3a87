#!/usr/bin/env bash
# The GPU benchmark, self-contained: builds envlight (release) unless a built binary is given or
# found, then prints the paper's Table 1 on the GPU (32…1024, irradiance + 8 Phong lobes, 1024²
# angular input) with the adapter in the header, and the GPU capture merge rate (1280×720 frames
# into a 1024² map). Needs a Vulkan, Metal or DX12 driver (NVIDIA: the driver's Vulkan ICD and
# libvulkan1). On a machine without network, build here first (`cargo build --release -p
# envlight-cli`) and copy target/release/envlight with this repository; wgpu loads the Vulkan
# loader at run time, so the binary needs nothing else.
#
#   scripts/bench-gpu.sh [path/to/envlight] [--sizes 32,64,128,256,512,1024] [--gpu NAME]
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
bin=""
if [ $# -gt 0 ] && [ -x "$1" ]; then bin="$1"; shift; fi
if [ -z "$bin" ] && [ -x "$here/target/release/envlight" ] && [ -z "${ENVLIGHT_REBUILD:-}" ]; then
  bin="$here/target/release/envlight"
fi
if [ -z "$bin" ]; then
  source "$here/scripts/ensure-tools.sh"
  export PATH="$HOME/.cargo/bin:$PATH"
  cargo build --release --quiet --manifest-path "$here/Cargo.toml" -p envlight-cli
  bin="$here/target/release/envlight"
fi
sizes="32,64,128,256,512,1024"
args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --sizes) sizes="$2"; shift 2 ;;
    *) args+=("$1"); shift ;;
  esac
done
command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader || true
echo
"$bin" bench --backend gpu --sizes "$sizes" ${args[@]+"${args[@]}"}
echo
"$bin" bench-capture --frames 60 --backend gpu ${args[@]+"${args[@]}"}
