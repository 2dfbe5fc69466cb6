# Sourced by the scripts that run on the GPU machine after `tar -xzf gpu.tgz`
# (tools/gpu_raycast_ab.sh, tools/gpu_raycast_variants.sh): the packed programs' environment, a copy
# of everything printed in $OUT/all.txt, BIN, and B SECONDS FILTER (one benchmark group of
# vdbloc_bench, its result lines only, under a header naming the tunings and the library).
set -uo pipefail
export LD_LIBRARY_PATH=$PWD/gpu/lib PATH=$PWD/gpu/bin:$PATH VDBLOC_DATA_DIR=$PWD/gpu/extra
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json VDBLOC_BENCH_MAPS=${VDBLOC_BENCH_MAPS:-hdl,sphere}
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
exec > >(tee "$OUT/all.txt") 2>&1
BIN=$PWD/gpu/bin
B() {
  local s=$1; shift
  echo "== $1 (cuda: ${VDBLOC_CUDA_RAYCAST:-default}; vulkan: $(env | grep '^VDBLOC_VK_RAYCAST_' | tr '\n' ' '); lib ${LD_LIBRARY_PATH%%:*}) $(date +%T)"
  timeout "$s" "$BIN/vdbloc_bench" --benchmark_filter="$1" --benchmark_min_time=0.1 2>&1 | grep '^BM_' | cut -c1-400
}
