#!/usr/bin/env bash
# One row of the quality study (experiments/2026-12-18-quality.md): trains the demo's recipe on
# a synthetic world with extra train flags, then scores the model on the world's held-out drive
# (Eigen protocol, abs_rel by depth range) and on the 20 real KITTI frames of ../shared/data
# (their velodyne as ground truth; a development set, never trained on).
#   bash scripts/quality.sh RUN_DIR WORLD_DIR [monoba train flags...]
# WORLD_DIR is `monoba synth`'s output; its snippets and ground truth are made beside it once.
# ALSO_WORLDS="DIR..." scores the model on those worlds' held-out drives too.
# PREPARE_FLAGS="..." prepares the snippets with those flags, into WORLD_DIR.prepared-SUFFIX
# (SUFFIX from the flags), so runs with different snippets share a world.
# PREPARE_SIZE=WxH prepares the snippets at that size (default 104x32); 208x64 gives the loss
# images at twice the input size (docs/training.md), into WORLD_DIR.prepared-208x64.
set -euo pipefail
cd "$(dirname "$0")/.."
monoba=${MONOBA:-target/release/monoba}
run=$1 world=$2
shift 2
steps=${STEPS:-2600}
shared=${MONOBA_SHARED_DATA:-../shared/data}
split=$world/splits/test_files.txt
[ -f "$world.gt.npz" ] || "$monoba" export-gt --kitti-raw "$world" --split "$split" --out "$world.gt.npz"
prepare_flags=${PREPARE_FLAGS:-}
size=${PREPARE_SIZE:-104x32}
[[ $size =~ ^[0-9]+x[0-9]+$ ]] || { echo "quality.sh: PREPARE_SIZE must be WxH, got '$size'" >&2; exit 2; }
prepared=$world.prepared${prepare_flags:+-$(printf '%s' "$prepare_flags" | tr -c 'a-z0-9' '-')}
[ "$size" = 104x32 ] || prepared=$prepared-$size
# shellcheck disable=SC2086 # the flags are meant to split into words
[ -f "$prepared/prepare.json" ] || "$monoba" prepare --kitti-raw "$world" --out "$prepared" --width "${size%x*}" --height "${size#*x}" --force $prepare_flags
# A folder whose training still runs (it holds the run's lock) is not this script's to delete.
if [ -e "$run/train.lock" ] && ! flock -n "$run/train.lock" true; then
  echo "quality.sh: $run is in use by a running training (its train.lock is held); not replacing it" >&2
  exit 1
fi
rm -rf "$run"
"$monoba" train --data "$prepared" --run "$run" --preset cpu-demo --max-steps "$steps" \
  --set budget.max_minutes=null --eval-kitti-raw "$world" --eval-split "$split" \
  --eval-gt "$world.gt.npz" "$@" | tail -n 4
"$monoba" predict --checkpoint "$run" --split "$split" --kitti-raw "$world" --out "$run/pred-test" --png false >/dev/null
echo "== $run on the held-out drive"
"$monoba" eval --gt "$world.gt.npz" --pred "$run/pred-test/disparities.npy" | sed -n '1,7p'
for other in ${ALSO_WORLDS:-}; do
  [ -f "$other.gt.npz" ] || "$monoba" export-gt --kitti-raw "$other" --split "$other/splits/test_files.txt" --out "$other.gt.npz" >/dev/null
  name=$(basename "$other")
  "$monoba" predict --checkpoint "$run" --split "$other/splits/test_files.txt" --kitti-raw "$other" --out "$run/pred-$name" --png false >/dev/null
  echo "== $run on the held-out drive of $other"
  "$monoba" eval --gt "$other.gt.npz" --pred "$run/pred-$name/disparities.npy" | sed -n '1,7p'
done
real=$shared/kitti_raw_sample
if [ -d "$real" ]; then
  mkdir -p "$run/real"
  for f in $(seq 0 19); do echo "2011_09_26/2011_09_26_drive_0000_sync $f l"; done > "$run/real/split.txt"
  "$monoba" export-gt --kitti-raw "$real" --split "$run/real/split.txt" --out "$run/real/gt.npz" >/dev/null
  "$monoba" predict --checkpoint "$run" --split "$run/real/split.txt" --kitti-raw "$real" --out "$run/real/pred" --png false >/dev/null
  echo "== $run on frames 0-19 of the real KITTI clip (the transfer protocol's development set)"
  "$monoba" eval --gt "$run/real/gt.npz" --pred "$run/real/pred/disparities.npy" | sed -n '1,7p'
fi
