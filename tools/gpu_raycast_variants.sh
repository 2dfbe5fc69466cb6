#!/usr/bin/env bash
# Runs on the GPU machine (device tool) after `tar -xzf gpu.tgz` (packed by tools/gpu_pack.sh):
# the GPU tests, then the raycast rows of this build under each CUDA tuning
# given (VDBLOC_CUDA_RAYCAST, docs/raycast.md) and each Vulkan variant (VDBLOC_VK_RAYCAST_*), every
# variant REPS times (2), in one call so that the rows compare; the clock variants print where the one-pose
# kernel's time goes (the persistent fused kernel: per-ray cycles, thread end times).
# Usage there:
#   bash tools/gpu_raycast_variants.sh [-n REPS] [-o OLD_LIB_DIR] [-r ROWS_REGEX] [-c "CLOCK_VARIANT ..."]
#                                      [-s "STATS_VARIANT ..."]
#                                      [-p "PROFILE_VARIANT ..."] [-k KERNEL_REGEX] [-f BENCH_NAME]
#                                      [-v "VK_VARIANT ..."] CUDA_VARIANT...
# CUDA_VARIANT: a VDBLOC_CUDA_RAYCAST value, or "old" (the libvdbloc.so.0 in OLD_LIB_DIR, default
# tuning). VK_VARIANT: KEY=V[,KEY=V] for VDBLOC_VK_RAYCAST_KEY (ORDER, SLICE, DIST), "-" for none,
# or "old". CLOCK_VARIANT: a VDBLOC_CUDA_RAYCAST value with clock=1, run once for the one-pose
# hdl_map rows with the per-ray clock and thread timeline (printClock in kernels/raycast.cu).
# STATS_VARIANT: a VDBLOC_CUDA_RAYCAST value ("-": the default) under which the 64-pose hdl_map
# row runs with stats=1: the wavefront's queue lengths and the time of each march / refinement pass
# (the last cast's line), i.e. how much of a 64-pose cast the resolution of candidates takes.
# PROFILE_VARIANT: a VDBLOC_CUDA_RAYCAST value ("-": the default) under which Nsight Compute (where
# installed) profiles one fused cast of the hdl_map submap: occupancy, scheduler and warp state
# statistics, the SMs' active cycles (min / avg / max: how evenly the SMs are loaded) and the
# source lines that stall most (SourceCounters; with -lineinfo builds they name CUDA lines). -k and
# -f profile another kernel of another benchmark instead, e.g. the refinement pass of the 64-pose
# wavefront: -p - -k waveRefineKernel -f 'BM_Raycast/hdl/os0-128/poses:64/cuda/refined/real_time'
# (the 4th launch matching KERNEL_REGEX is profiled). e.g.
#   bash tools/gpu_raycast_variants.sh -o liboldd -v "old - ORDER=32 SLICE=1048576" old order=1 order=32
# Everything also lands in $OUT/all.txt, the clocks in $OUT/clocks.csv.
source "$(dirname "$0")/gpu_env.sh"
ROWS='BM_Raycast/(hdl|sphere)/os0-128/poses:(1|64)/cuda/(refined|naive)|BM_Submap/(hdl|sphere)/os0-128/raycast/cuda'
VK=""
OLD=""
CLOCK=""
STATS=""
PROFILE=""
PKERNEL=castKernel
PBENCH='BM_Submap/hdl/os0-128/raycast/cuda/real_time'
REPS="1 2"
while getopts "c:f:k:n:o:p:r:s:v:" o; do
  case $o in
    s) STATS=$OPTARG ;;
    p) PROFILE=$OPTARG ;;
    k) PKERNEL=$OPTARG ;;
    f) PBENCH=$OPTARG ;;
    n) REPS=$(seq 1 "$OPTARG") ;;
    c) CLOCK=$OPTARG ;;
    o) OLD=$(cd "$OPTARG" && pwd):$PWD/gpu/lib ;;
    r) ROWS=$OPTARG ;;
    v) VK=$OPTARG ;;
    *) exit 2 ;;
  esac
done
shift $((OPTIND - 1))
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv
# the clocks every 200 ms, to match against the rows' start times: $OUT/clocks.csv
nvidia-smi --query-gpu=timestamp,clocks.sm,clocks.mem,clocks_throttle_reasons.active --format=csv,noheader -lms 200 \
  > "$OUT/clocks.csv" 2>&1 &
CLOCKS_PID=$!
trap 'kill $CLOCKS_PID 2>/dev/null' EXIT
echo "== CUDA tests (label cuda)"
timeout 90 "$BIN/vdbloc_gpu_tests" 2>&1 | grep -E '^\[  (FAILED|PASSED|SKIPPED) |Failure|rays differ|^\[==========\]' | head -100
echo "== Vulkan raycast tests (NVIDIA driver)"
timeout 90 "$BIN/vdbloc_tests" --gtest_filter='RaycastVulkan.*' 2>&1 | grep -E '^\[  (FAILED|PASSED) |Failure|^\[==========\]' | head -8
for rep in $REPS; do
  for v in "$@"; do
    if [ "$v" = old ]; then
      [ -n "$OLD" ] && LD_LIBRARY_PATH=$OLD B 45 "$ROWS"
    else
      VDBLOC_CUDA_RAYCAST=$v B 45 "$ROWS"
    fi
  done
done
for v in $CLOCK; do
  for f in 'BM_Raycast/hdl/os0-128/poses:1/cuda/refined' 'BM_Submap/hdl/os0-128/raycast/cuda'; do
    echo "== clock $f ($v)"
    VDBLOC_CUDA_RAYCAST=$v timeout 20 "$BIN/vdbloc_bench" --benchmark_filter="$f" --benchmark_min_time=0.01 2>&1 |
      grep -E 'clock|^BM_' | tail -2 | cut -c1-4000
  done
done
for v in $STATS; do
  [ "$v" = - ] && v=""
  f='BM_Raycast/hdl/os0-128/poses:64/cuda/refined'
  echo "== stats $f (${v:-default})"
  VDBLOC_CUDA_RAYCAST=${v:+$v,}stats=1 timeout 30 "$BIN/vdbloc_bench" --benchmark_filter="$f" --benchmark_min_time=0.01 2>&1 |
    grep -E 'wavefront|^BM_' | tail -2 | cut -c1-4000
done
NCU=$(command -v ncu || ls /opt/nvidia/nsight-compute/*/ncu /usr/local/cuda/bin/ncu 2>/dev/null | head -1)
for v in $PROFILE; do
  [ -z "$NCU" ] && { echo "no ncu on this machine"; break; }
  [ "$v" = - ] && v=""
  echo "== ncu $PBENCH $PKERNEL (${v:-default})"
  VDBLOC_CUDA_RAYCAST=$v timeout 120 "$NCU" --kernel-name "regex:$PKERNEL" --launch-skip 3 --launch-count 1 \
    --section LaunchStats --section Occupancy --section SchedulerStats --section WarpStateStats --section SourceCounters \
    --metrics sm__cycles_active.min,sm__cycles_active.avg,sm__cycles_active.max,smsp__thread_inst_executed_per_inst_executed.ratio,gpu__time_duration.sum \
    "$BIN/vdbloc_bench" --benchmark_filter="$PBENCH" --benchmark_min_time=0.01 2>&1 |
    grep -vE '^(BM_|\s*$)' | cut -c1-300 | head -150
done
# Each map's Vulkan rows in a process of their own: over a long process of mostly idle GPU time
# (downloads, unpacking) the NVIDIA driver lowers the SM clock for Vulkan (1,980 -> 1,590 MHz in
# session 18), and the rows timed last (the sphere's) ran at half speed.
VB() { for m in ${VDBLOC_BENCH_MAPS//,/ }; do VDBLOC_BENCH_MAPS=$m B 60 "$1"; done; }
VR=${VK_ROWS:-'BM_Raycast/(hdl|sphere)/os0-128/poses:(1|64)/vulkan/refined|BM_Submap/hdl/os0-128/raycast/vulkan'}
for rep in $REPS; do
  for g in $VK; do
    if [ "$g" = old ]; then
      [ -n "$OLD" ] && LD_LIBRARY_PATH=$OLD VB "$VR"
    elif [ "$g" = - ]; then
      VB "$VR"
    else
      (export $(echo "$g" | tr ',' ' ' | sed 's/\([A-Z]*\)=/VDBLOC_VK_RAYCAST_\1=/g'); VB "$VR")
    fi
  done
done
echo "== done $(date +%T)"
