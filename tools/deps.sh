#!/usr/bin/env bash
# Installs the Debian packages vdbloc needs, only those missing. Idempotent and quiet.
# Usage: tools/deps.sh [--with-pcl-full]   (sourced by demo.sh and test.sh)
set -euo pipefail
PKGS=(
  build-essential cmake pkg-config ninja-build ccache
  libeigen3-dev libnanoflann-dev libtbb-dev libyaml-cpp-dev libcli11-dev nlohmann-json3-dev libfmt-dev libspdlog-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libnanovdb-dev libopenvdb-dev libboost-iostreams-dev libblosc-dev
  libvulkan-dev mesa-vulkan-drivers glslang-tools glslang-dev spirv-tools
  libpcl-dev
  libbz2-dev zlib1g-dev libpng-dev
  python3 python3-pip python3-venv
)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "deps.sh: installing ${#missing[@]} missing Debian packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
else
  echo "deps.sh: all Debian packages present"
fi
