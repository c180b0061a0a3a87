#!/usr/bin/env bash
# The Python package's step of ./test.sh: creates .venv-py (git-ignored) with maturin, numpy, pytest,
# Ray and tqdm if missing, builds the abi3 wheel from the workspace, installs it, and runs pytest
# (the bindings against the CLI, and envlight.batch on a local Ray). pytest's exit code 5 (no tests
# collected) is a failure like any other non-zero code.
set -euo pipefail
cd "$(dirname "$0")/../.."
VENV=.venv-py
if [ ! -x "$VENV/bin/python" ]; then
  "${PYTHON:-python3}" -m venv "$VENV"
fi
if ! "$VENV/bin/python" -c "import maturin, numpy, pytest, ray, tqdm" 2>/dev/null; then
  echo "envlight: installing maturin, numpy, pytest, ray, tqdm into $VENV" >&2
  "$VENV/bin/pip" install -q --upgrade pip
  "$VENV/bin/pip" install -q "maturin>=1.7,<2" numpy pytest "ray>=2.9" tqdm
fi
# The CLI is the tests' oracle. Built as `cargo test --workspace --release` builds it (features
# unified over the workspace), so after ./test.sh's test step this is a no-op; `cargo build -p
# envlight-cli` would resolve other features and rebuild the CLI's release tree.
cargo test --release --workspace --no-run --quiet --test calibrate
rm -f target/wheels/envlight-*.whl
"$VENV/bin/maturin" build --release -q -m crates/envlight-py/Cargo.toml -o target/wheels -i "$VENV/bin/python"
"$VENV/bin/pip" install -q --force-reinstall --no-deps target/wheels/envlight-*.whl
cd crates/envlight-py
set +e
../../"$VENV"/bin/python -m pytest -q -p no:cacheprovider
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "envlight: pytest collected no tests: FAILED" >&2
  exit 1
fi
exit "$rc"
