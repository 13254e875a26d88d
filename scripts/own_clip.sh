#!/usr/bin/env bash
# One row of an own-clip study (docs/protocols.md, "Real clips"): trains a preset on a real KITTI
# raw drive's own frames (no labels), then scores it on every frame with a velodyne scan, with a
# constant depth's score beside it (Eigen protocol, abs_rel by depth range).
#   bash scripts/own_clip.sh RUN_DIR [monoba train flags...]
# KITTI_RAW (default ../shared/data/kitti_raw_sample) and DRIVE (2011_09_26_drive_0000_sync) pick
# the clip; PRESET (own-clip) the preset; STEPS the steps (default: the preset's budget); SIZE=WxH
# (104x32) the input; PREPARE_FLAGS extra `prepare` flags (snippets into their own folder).
# The clip's ground truth and snippets are made once, beside RUN_DIR's parent, and reused.
set -euo pipefail
cd "$(dirname "$0")/.."
monoba=${MONOBA:-target/release/monoba}
run=$1
shift
raw=${KITTI_RAW:-${MONOBA_SHARED_DATA:-../shared/data}/kitti_raw_sample}
drive=${DRIVE:-2011_09_26_drive_0000_sync}
preset=${PRESET:-own-clip}
steps=${STEPS:-}
size=${SIZE:-104x32}
[[ $size =~ ^[0-9]+x[0-9]+$ ]] || { echo "own_clip.sh: SIZE must be WxH, got '$size'" >&2; exit 2; }
date=${drive:0:10}
[ -d "$raw/$date/$drive/image_02/data" ] || { echo "own_clip.sh: no $raw/$date/$drive/image_02/data" >&2; exit 2; }
base=$(dirname "$run")/$drive
mkdir -p "$base"
split=$base/scanned.txt
if [ ! -f "$split" ]; then
  for f in "$raw/$date/$drive"/velodyne_points/data/*.bin; do
    n=$(basename "$f" .bin)
    ls "$raw/$date/$drive/image_02/data/$n".* >/dev/null 2>&1 && echo "$date/$drive $n l"
  done > "$split"
fi
[ -f "$base/gt.npz" ] || "$monoba" export-gt --kitti-raw "$raw" --split "$split" --out "$base/gt.npz" >/dev/null
prepare_flags=${PREPARE_FLAGS:-}
prepared=$base/prepared-$size${prepare_flags:+-$(printf '%s' "$prepare_flags" | tr -c 'a-z0-9' '-')}
# shellcheck disable=SC2086 # the flags are meant to split into words
[ -f "$prepared/prepare.json" ] || "$monoba" prepare --kitti-raw "$raw" --drive "$drive" --out "$prepared" \
  --width "${size%x*}" --height "${size#*x}" --force $prepare_flags | tail -n 1
# A folder whose training still runs (it holds the run's lock) is not this script's to delete.
if [ -e "$run/train.lock" ] && ! flock -n "$run/train.lock" true; then
  echo "own_clip.sh: $run is in use by a running training (its train.lock is held); not replacing it" >&2
  exit 1
fi
rm -rf "$run"
"$monoba" train --data "$prepared" --run "$run" --preset "$preset" --width "${size%x*}" --height "${size#*x}" \
  ${steps:+--max-steps "$steps"} --set budget.max_minutes=null --eval-kitti-raw "$raw" --eval-split "$split" \
  --eval-gt "$base/gt.npz" "$@" | tail -n 4
"$monoba" predict --checkpoint "$run" --split "$split" --kitti-raw "$raw" --out "$run/pred" --png false >/dev/null
echo "== $run on the $(wc -l < "$split") scanned frames of $drive (own clip)"
"$monoba" eval --gt "$base/gt.npz" --pred "$run/pred/disparities.npy" --json "$run/eval.json" | sed -n '1,7p'
python3 - "$run/pred/disparities.npy" "$base/constant.npy" <<'EOF' 2>/dev/null || true
import sys, numpy as np
np.save(sys.argv[2], np.ones_like(np.load(sys.argv[1])))
EOF
if [ -f "$base/constant.npy" ]; then
  echo "== a constant depth on the same frames"
  "$monoba" eval --gt "$base/gt.npz" --pred "$base/constant.npy" | sed -n '4,7p'
fi
