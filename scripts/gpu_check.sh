#!/usr/bin/env bash
# Issue 19's GPU checks in one go, for a GPU machine that reaches nothing outside.
#
#   bash scripts/gpu_check.sh build
#       Here (registries reachable): builds gpu-bundle/ with the release `monoba`, the
#       `gpu_backend` test and the `train_step` bench, all with `--features vulkan`, stripped
#       (carry `gpu-bundle` to the GPU machine).
#   bash scripts/gpu_check.sh run [--device vulkan|flex] [--minutes M] [--quick] [--out DIR]
#       There: (1) the machine, (2) the objective and its gradients on the GPU against the CPU,
#       (3) a checkpoint written on the GPU resumed on the CPU and back, (4) the paper's step
#       beside PyTorch CUDA eager at 128x416 batch 4, 192x640 batch 3 and larger batches, with
#       snippets/s and GPU memory, (5) the paper preset (alpha = 1, with its additions) trained for
#       M minutes (default 3) on a synthetic world of several thousand frames, with its Eigen
#       curve on the world's held-out drive. `--device flex` runs it all on the CPU (to test the
#       script); `--quick` shrinks sizes and the world for that. Output: DIR (default
#       $OUT or gpu-out), a summary in DIR/summary.txt.
# GPU_BUNDLE (default gpu-bundle) names the bundle folder; GPU_FEATURES (default the vulkan
# features) the build's features: GPU_FEATURES= builds a CPU-only bundle, to test the script.
set -uo pipefail
cd "$(dirname "$0")/.."
bundle=${GPU_BUNDLE:-gpu-bundle}

# The executable of target $1 among cargo's JSON messages on stdin.
executable() {
  python3 -c 'import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == sys.argv[1]:
        print(m["executable"])' "$1"
}

build() {
  local features=${GPU_FEATURES-monoba-cli/vulkan,monoba-core/vulkan} target=target/gpu-release
  [ -z "$features" ] && target=target
  mkdir -p "$bundle"
  cargo build --release --target-dir "$target" --workspace --bins --features "$features" || exit 1
  cp "$target/release/monoba" "$bundle/monoba"
  # The test and bench executables' paths come from cargo's JSON messages.
  local exe
  exe=$(cargo test --release --no-run --target-dir "$target" --workspace --features "$features" \
    --test gpu_backend --message-format=json 2>/dev/null | executable gpu_backend)
  [ -n "$exe" ] || { echo "gpu_backend test did not build"; exit 1; }
  cp "$exe" "$bundle/gpu_backend"
  exe=$(cargo bench --no-run --target-dir "$target" --workspace --features "$features" \
    --bench train_step --message-format=json 2>/dev/null | executable train_step)
  [ -n "$exe" ] || { echo "train_step bench did not build"; exit 1; }
  cp "$exe" "$bundle/train_step"
  strip "$bundle"/monoba "$bundle"/gpu_backend "$bundle"/train_step
  # The device tool carries at most 64 MiB: the binaries travel xz-compressed.
  xz -f -T0 -6 "$bundle"/monoba "$bundle"/gpu_backend "$bundle"/train_step
  du -ch "$bundle"/*
}

# The bundle's binaries, decompressed into $1/bin (the carried files may be read-only).
unpack() {
  mkdir -p "$1/bin"
  local f
  for f in "$bundle"/*.xz; do
    [ -e "$f" ] && xz -dc "$f" > "$1/bin/$(basename "$f" .xz)" && chmod +x "$1/bin/$(basename "$f" .xz)"
  done
}

run() {
  local device=vulkan minutes=3 quick=0 out=${OUT:-gpu-out}
  while [ $# -gt 0 ]; do
    case $1 in
      --device) device=$2; shift 2 ;;
      --minutes) minutes=$2; shift 2 ;;
      --quick) quick=1; shift ;;
      --out) out=$2; shift 2 ;;
      *) echo "unknown flag $1"; exit 2 ;;
    esac
  done
  local monoba_device=$device
  [ "$device" = flex ] && monoba_device=cpu
  mkdir -p "$out"
  unpack "$out"
  bundle=$out/bin
  local monoba=$bundle/monoba
  [ -x "$monoba" ] || monoba=target/release/monoba
  local summary=$out/summary.txt
  : > "$summary"
  say() { echo "$*" | tee -a "$summary"; }

  say "== 1. the machine"
  if command -v nvidia-smi > /dev/null; then
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee -a "$summary"
  else
    say "no nvidia-smi"
  fi
  say "vulkan loader: $(ldconfig -p 2>/dev/null | grep -c 'libvulkan.so.1') found"
  python3 -c 'import torch; print("torch", torch.__version__, "cuda", torch.cuda.is_available())' 2>&1 | tee -a "$summary"

  say "== 2. objective and gradients on the GPU against the CPU (gpu_backend)"
  if [ -x "$bundle/gpu_backend" ]; then
    "$bundle/gpu_backend" --nocapture > "$out/gpu_backend.txt" 2>&1
    say "gpu_backend exit $?: $(grep -E 'test result|no GPU|relative' "$out/gpu_backend.txt" | tr '\n' ' ')"
  else
    say "no $bundle/gpu_backend (run 'build' first): skipped"
  fi

  say "== 3. a checkpoint written on $device resumes on the CPU, and back"
  local tiny=$out/tiny
  rm -rf "$tiny"
  "$monoba" synth --out "$tiny/world" --drives 2 --frames 8 --width 128 --height 40 > /dev/null &&
    "$monoba" prepare --kitti-raw "$tiny/world" --out "$tiny/prep" --width 48 --height 16 --val-percent 20 > /dev/null
  local t="train --data $tiny/prep --run $tiny/run --width 48 --height 16 --channel-divisor 8 --batch-size 2 --validate-every 1000 --checkpoint-every 1"
  local ok=1
  $monoba $t --max-steps 2 --device "$monoba_device" > "$out/ckpt1.txt" 2>&1 || ok=0
  $monoba $t --max-steps 4 --resume --device cpu > "$out/ckpt2.txt" 2>&1 || ok=0
  $monoba $t --max-steps 6 --resume --device "$monoba_device" > "$out/ckpt3.txt" 2>&1 || ok=0
  say "$(head -1 "$out/ckpt1.txt")"
  say "checkpoint $device -> cpu -> $device: $([ $ok = 1 ] && grep -c '"kind":"step"' "$tiny/run/log.jsonl" || echo FAILED) step records (want 6)"

  say "== 4. the paper's step beside PyTorch eager"
  local refdev=cpu
  python3 -c 'import torch,sys; sys.exit(0 if torch.cuda.is_available() else 1)' 2>/dev/null && refdev=cuda
  local sizes="4:128:416 3:192:640 8:128:416 16:128:416" divisor=1
  rm -f "$out"/mem-*.pid
  [ $quick = 1 ] && sizes="1:32:104 2:32:104"
  say "batch height width | monoba s/step | PyTorch ($refdev) s/step | ratio | monoba snippets/s | peak GPU MiB (nvidia-smi)"
  for size in $sizes; do
    IFS=: read -r b h w <<< "$size"
    local mem=$out/mem-$b-$h-$w.txt
    : > "$mem"
    if command -v nvidia-smi > /dev/null; then
      nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits -lms 200 > "$mem" &
      echo $! > "$mem.pid"
    fi
    local bench_dev=$device
    [ -x "$bundle/train_step" ] || { say "no $bundle/train_step: skipped"; break; }
    MONOBA_BENCH_DEVICE=$bench_dev MONOBA_REFERENCE_DEVICE=$refdev MONOBA_BENCH_BATCH=$b \
      MONOBA_BENCH_HEIGHT=$h MONOBA_BENCH_WIDTH=$w MONOBA_BENCH_DIVISOR=$divisor MONOBA_BENCH_STEPS=3 \
      "$bundle/train_step" > "$out/step-$b-$h-$w.txt" 2>&1
    [ -f "$mem.pid" ] && kill "$(cat "$mem.pid")" 2>/dev/null
    local ours theirs peak
    ours=$(grep -oE '[0-9.]+ s/step' "$out/step-$b-$h-$w.txt" | head -1 | cut -d' ' -f1)
    theirs=$(grep -oE 'seconds_per_step=[0-9.]+' "$out/step-$b-$h-$w.txt" | head -1 | cut -d= -f2)
    peak=$(sort -n "$mem" 2>/dev/null | tail -1)
    say "$b $h $w | ${ours:-?} | ${theirs:-?} | $(python3 -c "print(f'{$ours/$theirs:.2f}x')" 2>/dev/null || echo ?) | $(python3 -c "print(f'{$b/$ours:.1f}')" 2>/dev/null || echo ?) | ${peak:-n/a}"
  done

  say "== 5. the paper preset on a synthetic world, $minutes minutes on $device"
  local world=$out/world drives=16 frames=200 tw=416 th=128
  [ $quick = 1 ] && drives=3 frames=20
  local big=$out/paper
  rm -rf "$world" "$world.prepared" "$big"
  "$monoba" synth --out "$world" --drives $drives --frames $frames --style mixed --randomize > /dev/null || say "synth FAILED"
  "$monoba" prepare --kitti-raw "$world" --out "$world.prepared" --width $tw --height $th > /dev/null || say "prepare FAILED"
  "$monoba" export-gt --kitti-raw "$world" --split "$world/splits/test_files.txt" --out "$world.gt.npz" > /dev/null || say "export-gt FAILED"
  local extra=()
  [ $quick = 1 ] && extra=(--channel-divisor 8 --batch-size 2)
  "$monoba" train --data "$world.prepared" --run "$big" --preset paper --device "$monoba_device" \
    --max-minutes "$minutes" --validate-every "$([ $quick = 1 ] && echo 5 || echo 250)" \
    --eval-kitti-raw "$world" --eval-split "$world/splits/test_files.txt" --eval-gt "$world.gt.npz" \
    "${extra[@]}" > "$out/paper-train.txt" 2>&1 || say "paper training FAILED: $(tail -2 "$out/paper-train.txt")"
  head -3 "$out/paper-train.txt" | tee -a "$summary"
  grep -E "^trained" "$out/paper-train.txt" | tee -a "$summary"
  say "Eigen curve (step, abs_rel, a1) on the held-out drive:"
  python3 - "$big/log.jsonl" <<'EOF' | tee -a "$summary"
import json, sys
for line in open(sys.argv[1]):
    r = json.loads(line)
    m = r.get("metrics")
    if r.get("kind") == "validation" and m:
        print(f"  step {r['step']:6d}  abs_rel {m['abs_rel']:.3f}  a1 {m['a1']:.3f}")
EOF
  cp "$big/curves.png" "$out/paper-curves.png" 2>/dev/null
  say "done: $out"
}

case ${1:-} in
  build) build ;;
  run) shift; run "$@" ;;
  *) sed -n '2,16p' "$0"; exit 2 ;;
esac
