# Sourced by tools/demo.sh and tools/test.sh: installs what is missing, configures and builds.
# Environment: BUILD_DIR (default build), VDBLOC_CMAKE_ARGS (extra cmake arguments), JOBS.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
BUILD_DIR=${BUILD_DIR:-build}
JOBS=${JOBS:-$(nproc)}
# ccache (when installed) keys on paths relative to the checkout, so the CPU-only build reuses objects.
export CCACHE_BASEDIR="$ROOT"

"$ROOT/tools/deps.sh"

# Python tools (plots, evo cross-check) live in a virtual environment inside the build folder.
VENV="$ROOT/$BUILD_DIR/venv"
setup_python() {
  if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV" >/dev/null
  fi
  if ! "$VENV/bin/python" -c "import numpy, matplotlib, evo" >/dev/null 2>&1; then
    echo "common.sh: installing Python packages (numpy, matplotlib, evo) into $VENV"
    "$VENV/bin/python" -m pip install -q --disable-pip-version-check numpy matplotlib evo
  fi
  export VDBLOC_PYTHON="$VENV/bin/python"
}

configure_and_build() {
  local targets=("$@")
  local gen=()
  command -v ninja >/dev/null && [ ! -f "$BUILD_DIR/Makefile" ] && gen=(-G Ninja)
  if [ ! -f "$BUILD_DIR/CMakeCache.txt" ]; then
    cmake -S . -B "$BUILD_DIR" "${gen[@]}" -DCMAKE_BUILD_TYPE=Release ${VDBLOC_CMAKE_ARGS:-} >/dev/null
  fi
  cmake --build "$BUILD_DIR" -j "$JOBS" ${targets[@]:+--target "${targets[@]}"}
}
