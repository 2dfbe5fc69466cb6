#!/usr/bin/env bash
# Installs what is missing, builds, generates the built-in Spot scenario, localizes its scans in
# the prior map with the default configuration, evaluates against the exact ground truth and
# prints the results table. Output folder: build/demo (override with DEMO_OUT).
source "$(dirname "$0")/common.sh"
setup_python
configure_and_build vdbloc_cli
OUT=${DEMO_OUT:-$BUILD_DIR/demo}
"$BUILD_DIR/tools/vdbloc" demo --out "$OUT" ${DEMO_ARGS:-}
