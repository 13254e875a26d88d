#!/usr/bin/env bash
# The README's first command: everything that exists today, on the built-in data, no download.
#   1. generate the synthetic street world (KITTI raw layout, exact depth and pose truth);
#   2. export its Eigen-protocol ground truth from its velodyne scans;
#   3. evaluate the world's dense depth truth against it (checks the whole data chain);
#   3b. check the tree and prepare its training snippets (its test drive excluded);
#   4. on the real KITTI sample in ../shared/data (if present): export lidar ground truth,
#      prepare its frames, train a few steps on them, predict their depth and evaluate it
#      against the velodyne ground truth (the real-data path end to end; a few steps of
#      training learn nothing useful, `monoba demo` shows learning);
#   5. pose evaluation on a real KITTI odometry trajectory (ground truth against itself: ATE 0).
# Outputs go to out/ (ignored by git).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p monoba-cli
monoba=target/release/monoba
mkdir -p out

echo "== 1. synthetic world"
"$monoba" synth --out out/synth --force
test_drive=$(head -n 1 out/synth/splits/test_files.txt | cut -d' ' -f1 | cut -d/ -f2)

echo "== 2. ground truth from its lidar (Eigen protocol: lidar x, round(u)-1, monodepth2 duplicates)"
"$monoba" export-gt --kitti-raw out/synth --split out/synth/splits/test_files.txt --out out/synth_gt.npz

echo "== 3. dense truth (camera z) scored against the lidar ground truth"
"$monoba" eval --gt out/synth_gt.npz --pred "out/synth/truth/$test_drive/depth" --pred-kind depth

echo "== 3b. tree check and training snippets"
"$monoba" check out/synth | tail -n 1
"$monoba" prepare --kitti-raw out/synth --out out/prepared --force

shared=${MONOBA_SHARED_DATA:-../shared/data}
if [ -d "$shared/kitti_raw_sample" ]; then
  echo "== 4. real KITTI sample: lidar ground truth of its frames 0-19"
  for f in $(seq 0 19); do echo "2011_09_26/2011_09_26_drive_0000_sync $f l"; done > out/kitti_sample_split.txt
  "$monoba" export-gt --kitti-raw "$shared/kitti_raw_sample" --split out/kitti_sample_split.txt --out out/kitti_sample_gt.npz
  echo "== 4b. real KITTI sample: snippets, a short training, prediction, evaluation"
  "$monoba" prepare --kitti-raw "$shared/kitti_raw_sample" --out out/kitti_sample_prepared --width 104 --height 32 --val-percent 0 --force
  rm -rf out/kitti_sample_run
  "$monoba" train --data out/kitti_sample_prepared --run out/kitti_sample_run --preset cpu-demo \
    --batch-size 2 --max-steps 20 --eval-kitti-raw "$shared/kitti_raw_sample" \
    --eval-split out/kitti_sample_split.txt --eval-gt out/kitti_sample_gt.npz | tail -n 3
  "$monoba" predict --checkpoint out/kitti_sample_run --split out/kitti_sample_split.txt \
    --kitti-raw "$shared/kitti_raw_sample" --out out/kitti_sample_pred --npy false
  "$monoba" eval --gt out/kitti_sample_gt.npz --pred out/kitti_sample_pred/disparities.npy
  echo "== 5. pose protocols on KITTI odometry sequence 09"
  "$monoba" eval-pose --gt "$shared/kitti_odometry_poses/09.txt" --pred "$shared/kitti_odometry_poses/09.txt"
else
  echo "(skipping the real-data steps: $shared not found)"
fi
