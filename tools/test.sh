#!/usr/bin/env bash
# Installs what is missing, builds, and runs the whole test suite (CPU + lavapipe Vulkan).
# CUDA tests (label cuda) are built but only run on a machine with a GPU: `ctest -L cuda`.
# Also builds the library with CUDA and Vulkan OFF and runs its backend tests, unless
# VDBLOC_SKIP_NOGPU_BUILD=1.
source "$(dirname "$0")/common.sh"
setup_python
configure_and_build
echo "test.sh: running the suite (ctest -LE cuda)"
ctest --test-dir "$BUILD_DIR" -LE cuda --output-on-failure -j "$JOBS" --timeout 900

if [ "${VDBLOC_SKIP_NOGPU_BUILD:-0}" != "1" ]; then
  echo "test.sh: build with VDBLOC_CUDA=OFF VDBLOC_VULKAN=OFF"
  NOGPU="$BUILD_DIR-nogpu"  # same depth as $BUILD_DIR: identical relative paths, so ccache reuses objects
  if [ ! -f "$NOGPU/CMakeCache.txt" ]; then
    cmake -S . -B "$NOGPU" -G Ninja -DCMAKE_BUILD_TYPE=Release -DVDBLOC_CUDA=OFF -DVDBLOC_VULKAN=OFF \
      -DVDBLOC_BUILD_BENCH=OFF >/dev/null
  fi
  cmake --build "$NOGPU" -j "$JOBS" --target vdbloc_tests vdbloc_cli
  ctest --test-dir "$NOGPU" -LE cuda --output-on-failure -j "$JOBS" --timeout 900
  "$NOGPU/tools/vdbloc" backends
fi
echo "test.sh: done"
