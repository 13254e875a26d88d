#!/usr/bin/env bash
# The paper's ablation (Table 3 of Zhou et al. 2018) on one budget: the full method against
# the method without clip loss, without depth consistency and without super-resolution, each
# trained from the same seed for the same number of steps on the synthetic world, then scored
# by the Eigen protocol on its test drive. Prints one table row per variant.
#
#   bash scripts/ablation.sh [STEPS] [OUT]     (defaults: 1500 steps, out/ablation)
#
# The variants train the `paper` preset (PRESET=cpu-demo for the demo's) at the demo's data
# size, 104x32, so the table is the paper's objective and networks on a CPU budget.
# ABLATION_FLAGS adds train flags to every variant (e.g. "--step-threads 1 --seed 1").
#
# Run `monoba demo` first (it makes OUT_DEMO=out/demo: the world, its ground truth and the
# prepared snippets), or set OUT_DEMO to a folder laid out like it.
set -euo pipefail
cd "$(dirname "$0")/.."
steps=${1:-1500}
out=${2:-out/ablation}
demo=${OUT_DEMO:-out/demo}
cargo build --release -p monoba-cli
monoba=target/release/monoba
for f in "$demo/synth" "$demo/test_gt.npz" "$demo/prepared/train.txt"; do
  [ -e "$f" ] || { echo "missing $f: run \`monoba demo\` first" >&2; exit 1; }
done
mkdir -p "$out"
preset=${PRESET:-paper}
declare -A flags=(
  [full]=""
  [no-clip-loss]="--clip-loss false"
  [no-depth-consistency]="--depth-consistency false"
  [no-super-resolution]="--super-resolution false"
)
for name in full no-clip-loss no-depth-consistency no-super-resolution; do
  run="$out/$name"
  if [ -f "$run/checkpoints/latest" ]; then
    echo "== $name: already trained in $run"
  else
    echo "== $name: training $steps steps"
    # shellcheck disable=SC2086
    "$monoba" train --data "$demo/prepared" --run "$run" --preset "$preset" --width 104 --height 32 \
      --max-steps "$steps" --max-minutes 1000 ${flags[$name]} ${ABLATION_FLAGS:-} \
      --eval-kitti-raw "$demo/synth" --eval-split "$demo/synth/splits/test_files.txt" \
      --eval-gt "$demo/test_gt.npz" | tail -n 2
  fi
  "$monoba" predict --checkpoint "$run" --split "$demo/synth/splits/test_files.txt" \
    --kitti-raw "$demo/synth" --out "$run/predictions" --png false --npy false >/dev/null
  "$monoba" eval --gt "$demo/test_gt.npz" --pred "$run/predictions/disparities.npy" \
    --json "$run/eval.json" > "$run/eval.txt"
done
echo
echo "| variant | steps | abs_rel | sq_rel | rmse | rmse_log | a1 | a2 | a3 |"
echo "|---|---|---|---|---|---|---|---|---|"
for name in full no-clip-loss no-depth-consistency no-super-resolution; do
  row=$(grep -A1 "^ abs_rel |" "$out/$name/eval.txt" | tail -n 1 | tr -s " |" " " | sed "s/ *$//")
  echo "| $name | $steps |$(echo "$row" | sed 's/ \([^ ]*\)/ \1 |/g')"
done
