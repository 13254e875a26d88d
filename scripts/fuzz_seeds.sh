#!/usr/bin/env bash
# Builds the seed corpora of the fuzz targets in fuzz/corpus/<target>/ (ignored by git): files
# of a tiny synthetic world and its prepared snippets, arrays and poses from monoba's writers,
# pieces of the real KITTI sample in ../shared/data ($MONOBA_SHARED_DATA overrides; skipped
# with a message when absent), the committed seeds in fuzz/seeds/ and the flat 0.1 training
# configs of crates/train/tests/data.
#
#   bash scripts/fuzz_seeds.sh
set -euo pipefail
cd "$(dirname "$0")/.."
corpus=fuzz/corpus
mkdir -p "$corpus"
cargo run --quiet --release --manifest-path fuzz/Cargo.toml --example seeds -- "$corpus"
for dir in fuzz/seeds/*/; do
  target=$(basename "$dir")
  mkdir -p "$corpus/$target"
  cp "$dir"* "$corpus/$target/"
done
mkdir -p "$corpus/train_config"
cp crates/train/tests/data/config-0.1-*.json "$corpus/train_config/"
for f in "$corpus"/train_config/*.json; do
  # state.json, a NUL, then config.json: the input format of train_checkpoint.
  { cat fuzz/seeds/train_checkpoint/state.json; printf '\0'; cat "$f"; } \
    > "$corpus/train_checkpoint/with_$(basename "$f")"
done
for dir in "$corpus"/*/; do
  echo "$(basename "$dir"): $(ls "$dir" | wc -l) seeds"
done
