#!/bin/bash
# interFoam laminar damBreak (OpenFOAM v1912, Debian package), one core.
# Source: $TUTORIALS/multiphase/interFoam/laminar/damBreak/damBreak
# Changes vs tutorial: endTime 1 -> 0.4 s (writeInterval 0.05 s as in the tutorial: 8 written times).
# Kept: alpha.water, U, p, p_rgh per time. Mesh: 2268 hex cells (blockMesh, unchanged).
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
make_work "$TUTORIALS/multiphase/interFoam/laminar/damBreak/damBreak"
cp 0/alpha.water.orig 0/alpha.water
control endTime 0.4
run_logged blockMesh
run_logged setFields
run_logged interFoam
cut_down "$HERE"
rm -rf "$WORK"
