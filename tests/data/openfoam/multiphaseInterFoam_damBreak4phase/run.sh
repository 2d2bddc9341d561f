#!/bin/bash
# multiphaseInterFoam laminar damBreak4phase (OpenFOAM v1912, Debian package), one core.
# Source: $TUTORIALS/multiphase/multiphaseInterFoam/laminar/damBreak4phase
# Changes vs tutorial: endTime 6 -> 0.4 s (writeInterval 0.05 s as in the tutorial: 8 written times).
# Phases water, oil, mercury, air (constant/transportProperties). Mesh: 2268 hex cells (blockMesh, unchanged).
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
make_work "$TUTORIALS/multiphase/multiphaseInterFoam/laminar/damBreak4phase"
control endTime 0.4
prepare_mesh_and_fields
run_logged multiphaseInterFoam
cut_down "$HERE"
rm -rf "$WORK"
