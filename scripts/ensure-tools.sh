#!/usr/bin/env bash
# Installs what envlight's build needs, if missing: a Rust toolchain (rustup's, else Debian's cargo),
# rustfmt and clippy, the wasm32-unknown-unknown target (the core crates must build for it) with
# --wasm, and with --gpu Mesa's software Vulkan driver (lavapipe) so the GPU tests run without a GPU.
set -euo pipefail
if ! command -v cargo >/dev/null 2>&1; then
  [ -x "$HOME/.cargo/bin/cargo" ] && export PATH="$HOME/.cargo/bin:$PATH"
fi
if ! command -v cargo >/dev/null 2>&1; then
  echo "envlight: installing Rust (Debian cargo)" >&2
  apt-get update -qq && apt-get install -y -qq cargo rustfmt rust-clippy >/dev/null
fi
if command -v rustup >/dev/null 2>&1; then
  installed=$(rustup component list --installed 2>/dev/null || true)
  for c in rustfmt clippy; do
    echo "$installed" | grep -q "^$c" || rustup component add "$c" >&2
  done
  if [[ " $* " == *" --wasm "* ]] && ! rustup target list --installed | grep -q '^wasm32-unknown-unknown$'; then
    rustup target add wasm32-unknown-unknown >&2
  fi
fi

for arg in "$@"; do
  if [ "$arg" = "--gpu" ] && ! ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1; then
    echo "envlight: installing Mesa's Vulkan drivers (lavapipe) for the GPU tests" >&2
    if command -v apt-get >/dev/null 2>&1; then
      { apt-get install -y -qq mesa-vulkan-drivers || { apt-get update -qq && apt-get install -y -qq mesa-vulkan-drivers; }; } >/dev/null 2>&1 \
        || echo "envlight: could not install mesa-vulkan-drivers; GPU tests will say SKIPPED" >&2
    fi
  fi
done
