#!/usr/bin/env bash
# Coverage-guided fuzzing of every envlight parser (fuzz/fuzz_targets/*.rs) with libFuzzer.
#
#   scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]      (default: 60 s, every target)
#
# Builds the targets with SanitizerCoverage on the default (stable) toolchain — the flags
# cargo-fuzz passes, without needing cargo-fuzz or nightly; FUZZ_ASAN=1 adds AddressSanitizer
# (needs a nightly toolchain). Each target runs from its seeds (fuzz/seeds/T) and its growing corpus
# (fuzz/corpus/T, not committed) for the given time, under a 2 GiB RSS limit, a 10 s per-input
# timeout and a 512 MiB single-allocation cap (fuzz/src/lib.rs). Any crash, panic, OOM or timeout
# fails the script; the input is saved in fuzz/artifacts/T/. Prints a table: executions and corpus.
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$HOME/.cargo/bin:$PATH"
secs=${1:-60}
shift || true
if [ $# -gt 0 ]; then
  targets=("$@")
else
  targets=()
  for f in fuzz/fuzz_targets/*.rs; do targets+=("$(basename "$f" .rs)"); done
fi
host=$(rustc -vV | sed -n 's/^host: //p')
flags="-Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4"
flags+=" -Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table"
flags+=" -Cllvm-args=-sanitizer-coverage-trace-compares --cfg fuzzing"
toolchain=()
if [ "${FUZZ_ASAN:-0}" = 1 ]; then
  toolchain=(+nightly)
  flags+=" -Zsanitizer=address"
fi
# --target: keeps the instrumentation off build scripts and proc macros.
echo "== building the fuzz targets (fuzz/target)"
RUSTFLAGS="$flags" cargo "${toolchain[@]}" build --release --manifest-path fuzz/Cargo.toml \
  --target "$host" --bins
bin_dir=fuzz/target/$host/release
rows=()
failed=0
for t in "${targets[@]}"; do
  mkdir -p "fuzz/corpus/$t" "fuzz/artifacts/$t"
  log=$(mktemp)
  echo "== fuzzing $t for ${secs} s"
  set +e
  "$bin_dir/$t" -max_total_time="$secs" -rss_limit_mb=2048 -timeout=10 -close_fd_mask=1 \
    -print_final_stats=1 -artifact_prefix="fuzz/artifacts/$t/" "fuzz/corpus/$t" "fuzz/seeds/$t" >"$log" 2>&1
  rc=$?
  set -e
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  files=$(find "fuzz/corpus/$t" "fuzz/seeds/$t" -type f | wc -l)
  bytes=$(cat "fuzz/corpus/$t"/* "fuzz/seeds/$t"/* 2>/dev/null | wc -c)
  if [ $rc -eq 0 ]; then
    result=ok
  else
    result="FAILED (exit $rc)"
    failed=1
    echo "---- $t: libFuzzer output (tail)" >&2
    tail -40 "$log" >&2
  fi
  rows+=("| $t | $secs s | ${execs:-?} | $files files, $bytes bytes | $result |")
  rm -f "$log"
done
echo
echo "| target | time | executions | corpus (seeds + found) | result |"
echo "|---|---|---|---|---|"
printf '%s\n' "${rows[@]}"
exit $failed
