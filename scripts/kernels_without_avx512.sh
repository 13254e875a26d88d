#!/usr/bin/env bash
# Runs monoba's convolution-kernel tests on the AVX2 path: valgrind's virtual CPU reports no
# AVX-512, so the `gemm` crate's run-time dispatch takes its AVX2 kernels, as on a CPU
# without AVX-512. Usage: scripts/kernels_without_avx512.sh (needs valgrind).
set -euo pipefail
cd "$(dirname "$0")/.."
bin=$(cargo test --workspace --lib --no-run --message-format=json 2>/dev/null \
  | python3 -c 'import json,sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "monoba_core" \
       and m["profile"]["test"] and m.get("executable"):
        print(m["executable"])')
test -n "$bin" || { echo "kernels_without_avx512: monoba-core's test binary was not built" >&2; exit 1; }
MONOBA_EXPECT_SIMD=avx2+fma valgrind --quiet --error-exitcode=1 "$bin" kernel_tests --test-threads 1
