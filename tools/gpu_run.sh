#!/usr/bin/env bash
# Runs on the GPU machine (device tool) after `tar -xzf gpu.tgz` (packed by tools/gpu_pack.sh): every
# CUDA test, the Vulkan tests on the NVIDIA Vulkan driver, and the GPU benchmarks with their CPU baselines, in one call.
# Results land in $OUT (logs + JSON). Usage there:
#   [VDBLOC_GPU_TESTS_TIMEOUT=S] [VDBLOC_VULKAN_TESTS_TIMEOUT=S] bash tools/gpu_run.sh [SECONDS:REGEX ...]
#                                               (benchmark groups, run in this order, each under
#                                                its own time limit; default: everything, 300 s)
# Record with: python3 tools/bench_table.py OUT/bench_N.json
set -uo pipefail
export LD_LIBRARY_PATH=$PWD/gpu/lib PATH=$PWD/gpu/bin:$PATH
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
export VDBLOC_DATA_DIR=$PWD/gpu/extra
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
{
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv
  nproc
  vdbloc backends
} 2>&1 | tee "$OUT/machine.txt"
echo "== CUDA tests (label cuda)"
timeout "${VDBLOC_GPU_TESTS_TIMEOUT:-180}" vdbloc_gpu_tests --gtest_output=json:"$OUT/gpu_tests.json" 2>&1 | tee "$OUT/gpu_tests.log" | tail -30
echo "rc=${PIPESTATUS[0]}"
echo "== Vulkan-on-GPU tests"
timeout "${VDBLOC_VULKAN_TESTS_TIMEOUT:-150}" vdbloc_tests --gtest_filter='*Vulkan*' --gtest_output=json:"$OUT/vulkan_tests.json" 2>&1 | tee "$OUT/vulkan_tests.log" | grep -E '^\[ +(OK|FAILED|PASSED|SKIPPED) '
echo "rc=${PIPESTATUS[0]}"
[ $# -eq 0 ] && set -- "300:."
n=0
for g in "$@"; do
  n=$((n + 1))
  secs=${g%%:*}
  rx=${g#*:}
  echo "== benchmarks $n ($rx, ${secs} s)"
  timeout "$secs" vdbloc_bench --benchmark_filter="$rx" --benchmark_min_time=0.2 --benchmark_out="$OUT/bench_$n.json" \
    --benchmark_out_format=json 2>&1 | grep -v '^\*\*\*WARNING' | tee "$OUT/bench_$n.log" | grep '^BM_'
  echo "rc=${PIPESTATUS[0]}"
done
