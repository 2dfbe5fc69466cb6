#!/usr/bin/env bash
# Runs on the GPU machine (device tool) after `tar -xzf gpu.tgz` (packed by tools/gpu_pack.sh):
# the raycast and localization-step rows of this build against those of an
# older libvdbloc.so.0 in the same call, then this build's variants and diagnostics:
#   dist=0   (no cell-distance jumps in the march), ileaf=0 (map points by the index tree),
#   march_blocks=0 (march passes with unbounded registers), wfetch=1 (persistent wavefront march
#   passes), the wavefront's pass times (stats=1), the fused
#   kernel's per-ray clock (clock=1) and, where ncu is installed, the threads active per instruction.
# Usage there:  bash tools/gpu_raycast_ab.sh [OLD_LIB_DIR]   (a folder holding an older libvdbloc.so.0;
# without one only this build runs). Everything also lands in $OUT/all.txt. The public API the
# bench uses (VirtualScanner, Localizer) must be the same in both libraries.
source "$(dirname "$0")/gpu_env.sh"
OLD=${1:-}
[ -n "$OLD" ] && OLD=$(cd "$OLD" && pwd):$PWD/gpu/lib
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv
echo "== CUDA tests"
timeout 60 "$BIN/vdbloc_gpu_tests" 2>&1 | grep -E '^\[  (FAILED|PASSED|SKIPPED) |Failure|^\[==========\]' | head -30
R='BM_Raycast/(hdl|sphere)/os0-128/poses:(1|64)/cuda/(refined|naive)|BM_Submap/.*cuda'
B 45 "$R"
[ -n "$OLD" ] && LD_LIBRARY_PATH=$OLD B 45 "$R"
for f in 'BM_Raycast/hdl/os0-128/poses:1/cuda/refined' 'BM_Submap/hdl/os0-128/raycast/cuda'; do
  echo "== clock $f"
  VDBLOC_CUDA_RAYCAST=clock=1,persist=1 timeout 20 "$BIN/vdbloc_bench" --benchmark_filter="$f" --benchmark_min_time=0.01 2>&1 |
    grep -E 'clock|^BM_' | tail -2 | cut -c1-900
done
B 25 'BM_LocStepOs0/.*cuda'
[ -n "$OLD" ] && LD_LIBRARY_PATH=$OLD B 25 'BM_LocStepOs0/.*cuda'
echo "== wavefront passes"
for m in hdl sphere; do  # one line per map (the last iteration's)
  VDBLOC_CUDA_RAYCAST=wave=1,stats=1 timeout 20 "$BIN/vdbloc_bench" --benchmark_filter="BM_Raycast/$m/os0-128/poses:64/cuda/refined" \
    --benchmark_min_time=0.01 2>&1 | grep wavefront | tail -1 | cut -c1-600
done
for v in wfetch=1 dist=0 ileaf=0 march_blocks=0; do
  VDBLOC_CUDA_RAYCAST=$v B 30 'BM_Raycast/(hdl|sphere)/os0-128/poses:(1|64)/cuda/refined|BM_Submap/hdl.*cuda'
done
echo "== Vulkan raycast tests"
timeout 60 "$BIN/vdbloc_tests" --gtest_filter='RaycastVulkan.*' 2>&1 | grep -E '^\[  (FAILED|PASSED) |^\[==========\]' | head -5
B 60 'BM_Raycast/(hdl|sphere)/os0-128/poses:(1|64)/vulkan/refined'
echo "== SIMT efficiency (Nsight Compute: threads active per issued instruction, of 32), this build and the old library"
NCU=$(command -v ncu || ls /opt/nvidia/nsight-compute/*/ncu /usr/local/cuda/bin/ncu 2>/dev/null | head -1)
M=smsp__thread_inst_executed_per_inst_executed.ratio,sm__warps_active.avg.pct_of_peak_sustained_active,gpu__time_duration.sum
if [ -n "$NCU" ]; then
  for L in "$PWD/gpu/lib" ${OLD:+"$OLD"}; do
    for kf in 'castKernel BM_Raycast/hdl/os0-128/poses:1/cuda/refined' 'waveMarchKernel BM_Raycast/hdl/os0-128/poses:64/cuda/refined'; do
      set -- $kf
      echo "-- $1 $2 (${L%%:*})"
      LD_LIBRARY_PATH=$L timeout 60 "$NCU" --clock-control none -k regex:$1 -s 1 -c 1 --metrics $M "$BIN/vdbloc_bench" \
        --benchmark_filter="$2" --benchmark_min_time=0.01 2>&1 | grep -E 'thread_inst|warps_active|duration' | head -3
    done
  done
else
  echo "no ncu on this machine"
fi
echo "== balm (map built from 9 balm_seq scans, its first 64 poses)"
VDBLOC_BENCH_MAPS=balm B 70 'BM_Raycast/balm/(os0-128|vlp16)/poses:(1|64)/(cuda|vulkan)/(refined|naive)|BM_Submap/balm.*cuda'
date
