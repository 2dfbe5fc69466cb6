#!/usr/bin/env bash
# Packs this build's test and bench programs, their libraries and the part of the real data that
# the GPU tests and benchmarks read into gpu.tgz (../shared/device/pack.sh), and the commit into
# gpu_commit.txt, for the device tool (../shared/device/README.md). Run from anywhere:
#   tools/gpu_pack.sh [BUILD_DIR]     (default build; configured with CUDA on, e.g. by tools/test.sh)
# Then call the device tool's run with carry ["gpu.tgz", "gpu_commit.txt"] and a command such as
#   tar -xzf gpu.tgz && bash tools/gpu_raycast_variants.sh -n 1
# (tools/gpu_run.sh runs every GPU test and benchmark). The data subset (VDBLOC_DATA_DIR, else
# ../shared/data): hdl_map, kitti_pair and room_scans whole; balm_seq's poses and every 10th scan
# (the raycast bench's balm map; scan_000 for the preprocessing test); carmen2d's ACES log and map
# (the 2D CUDA tests). The whole of balm_seq and carmen2d would not fit the 64 MiB carry limit.
set -euo pipefail
cd "$(dirname "$0")/.."
B=${1:-build}
DATA=${VDBLOC_DATA_DIR:-../shared/data}
progs=("$B/tests/vdbloc_tests" "$B/tests/vdbloc_gpu_tests" "$B/bench/vdbloc_bench" "$B/tools/vdbloc")
for p in "${progs[@]}"; do
  [ -x "$p" ] || { echo "gpu_pack.sh: $p is missing: build with CUDA on first (cmake --build $B)" >&2; exit 1; }
done
if "$B/tools/vdbloc" backends 2>&1 | grep -q '^cuda: this vdbloc was built without CUDA'; then
  echo "gpu_pack.sh: $B was built without CUDA (configure with -DVDBLOC_CUDA=ON)" >&2
  exit 1
fi
for d in hdl_map kitti_pair room_scans balm_seq carmen2d/maps; do
  [ -d "$DATA/$d" ] || { echo "gpu_pack.sh: $DATA/$d not found (set VDBLOC_DATA_DIR to the real data)" >&2; exit 1; }
done
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
cp -r "$DATA/hdl_map" "$DATA/kitti_pair" "$DATA/room_scans" "$T/"
mkdir -p "$T/balm_seq" "$T/carmen2d/maps"
cp "$DATA/balm_seq/poses.txt" "$T/balm_seq/"
for i in 000 010 020 030 040 050 060 070 080; do cp "$DATA/balm_seq/scan_$i.pcd" "$T/balm_seq/"; done
cp "$DATA"/carmen2d/aces* "$T/carmen2d/"
cp "$DATA"/carmen2d/maps/aces-corrected.* "$T/carmen2d/maps/"
git log --oneline -1 > gpu_commit.txt
if ! git diff --quiet HEAD; then
  echo "gpu_pack.sh: note: the working tree differs from $(cut -d' ' -f1 gpu_commit.txt); the build may hold uncommitted changes" >&2
fi
rm -f gpu.tgz
../shared/device/pack.sh gpu "${progs[@]}" -- "$T"/*
bytes=$(stat -c %s gpu.tgz)
echo "gpu_pack.sh: gpu.tgz $((bytes / 1048576)) MiB, $(cat gpu_commit.txt)"
[ "$bytes" -lt $((64 * 1048576)) ] || { echo "gpu_pack.sh: gpu.tgz is over the 64 MiB carry limit" >&2; exit 1; }
