#!/usr/bin/env bash
# Runs on the GPU machine (device tool) after `tar -xzf gpu.tgz`, like tools/gpu_run.sh: one
# benchmark filter under several values of an environment variable (a kernel-shape sweep), each
# in its own process, results as $OUT/sweep_<k>.json + a one-line-per-run summary.
# Usage: bash tools/gpu_sweep.sh VAR 'REGEX' SECONDS_EACH VALUE [VALUE ...]
#   e.g. bash tools/gpu_sweep.sh VDBLOC_CUDA_RAYCAST 'BM_Raycast/hdl/os0-128/.*/cuda/refined' 30 \
#        'threads=128,minblocks=0,masks=0' 'threads=128,minblocks=4,masks=1'
set -uo pipefail
export LD_LIBRARY_PATH=$PWD/gpu/lib PATH=$PWD/gpu/bin:$PATH
export VDBLOC_DATA_DIR=$PWD/gpu/extra
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
var=$1 rx=$2 secs=$3
shift 3
k=0
for v in "$@"; do
  k=$((k + 1))
  echo "== sweep $k: $var=$v" | tee -a "$OUT/sweep.log"
  env "$var=$v" timeout "$secs" vdbloc_bench --benchmark_filter="$rx" --benchmark_min_time=0.2 \
    --benchmark_out="$OUT/sweep_$k.json" --benchmark_out_format=json 2>&1 | grep '^BM_' | \
    sed -E 's/ +/ /g' | tee -a "$OUT/sweep.log"
done
