#!/usr/bin/env bash
# Runs every fuzz target (fuzz/fuzz_targets/) for SECONDS each, one after another, and prints
# per target the executions, executions per second and final coverage. Exits non-zero if any
# target crashed, hung (over 10 s on one input) or went over 2048 MB; the input that did it is
# in fuzz/artifacts/<target>/. Not run by CI (see docs/fuzzing.md).
#
#   bash scripts/fuzz.sh SECONDS [TARGET...]
#
# Needs cargo-fuzz (`cargo install cargo-fuzz`) and the nightly toolchain. MONOBA_FUZZ_TRAIN=0
# leaves out the three targets of the training crate (their build compiles burn).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 1 ] || ! [[ $1 =~ ^[0-9]+$ ]]; then
  echo "usage: $0 SECONDS [TARGET...]" >&2
  exit 2
fi
budget=$1
shift
train=${MONOBA_FUZZ_TRAIN:-1}
# Debug assertions on: an integer overflow in a reader is a bug even where release wraps.
flags=(-O -a)
# The training crate's readers are serde_json over safe Rust, so its targets build without
# AddressSanitizer (`-s none`): burn compiled under ASan takes too long on a small machine (docs/fuzzing.md).
# libFuzzer still stops on a panic, a hang or RSS over the limit.
train_flags=(-s none --features train --target-dir target/train)
is_train() { [[ $1 == train_* ]]; }

if [ $# -gt 0 ]; then
  targets=("$@")
else
  mapfile -t targets < <(cd fuzz && cargo +nightly fuzz list)
fi
[ -d fuzz/corpus ] || bash scripts/fuzz_seeds.sh

(cd fuzz && cargo +nightly fuzz build "${flags[@]}")
if [ "$train" = 1 ]; then
  (cd fuzz && cargo +nightly fuzz build "${flags[@]}" "${train_flags[@]}")
fi

logs=fuzz/artifacts/logs
mkdir -p "$logs"
failed=()
printf '%-24s %12s %8s %7s %7s %s\n' target execs exec/s cov ft result
for t in "${targets[@]}"; do
  if is_train "$t" && [ "$train" != 1 ]; then
    continue
  fi
  extra=()
  is_train "$t" && extra=("${train_flags[@]}")
  mkdir -p "fuzz/corpus/$t"
  log="$logs/$t.log"
  status=0
  (cd fuzz && cargo +nightly fuzz run "${flags[@]}" "${extra[@]}" "$t" "corpus/$t" -- \
    -max_total_time="$budget" -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=2048 \
    -print_final_stats=1) >"$log" 2>&1 || status=$?
  execs=$(grep -o 'stat::number_of_executed_units:[[:space:]]*[0-9]*' "$log" | tail -n 1 | grep -o '[0-9]*$' || true)
  rate=$(grep -o 'stat::average_exec_per_sec:[[:space:]]*[0-9]*' "$log" | tail -n 1 | grep -o '[0-9]*$' || true)
  last=$(grep -E '^#[0-9]+' "$log" | tail -n 1 || true)
  cov=$(grep -o 'cov: [0-9]*' <<<"$last" | grep -o '[0-9]*' || true)
  ft=$(grep -o 'ft: [0-9]*' <<<"$last" | grep -o '[0-9]*' || true)
  if [ "$status" = 0 ]; then
    result=ok
  else
    result="FAILED (exit $status, see $log)"
    failed+=("$t")
  fi
  printf '%-24s %12s %8s %7s %7s %s\n' "$t" "${execs:-?}" "${rate:-?}" "${cov:-?}" "${ft:-?}" "$result"
done
if [ ${#failed[@]} -gt 0 ]; then
  echo "crashed, hung or out of memory: ${failed[*]}" >&2
  exit 1
fi
