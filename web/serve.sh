#!/usr/bin/env bash
# Serves the built app (web/dist) with `vite preview`: what `./run.sh web` runs and what the
# browser tests open, so a serving bug (headers, encodings) fails the tests too.
#   bash web/serve.sh [PORT] [HOST]     (default 4173 on all interfaces)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
cd "$here"
exec npx vite preview --host "${2:-0.0.0.0}" --port "${1:-4173}" --strictPort --bypass-lock
