#!/bin/bash
# multiphaseEulerFoam bubbleColumn (OpenFOAM v1912, Debian package), one core.
# Source: $TUTORIALS/multiphase/multiphaseEulerFoam/bubbleColumn
# Changes vs tutorial: endTime 100 -> 4 s, writeInterval 1 -> 0.5 s (8 written times).
# Mesh: 25 x 75 x 1 -> 10 x 30 x 1 hex cells in blockMeshDict (1875 -> 300, to keep the fixtures under 30 MB). Phases (air, water) with constant rho in constant/transportProperties (the older multiphaseEulerFoam).
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
make_work "$TUTORIALS/multiphase/multiphaseEulerFoam/bubbleColumn"
restore_orig
control endTime 4
control writeInterval 0.5
block_counts '(25 75 1)' '(10 30 1)'
prepare_mesh_and_fields
run_logged multiphaseEulerFoam
cut_down "$HERE"
rm -rf "$WORK"
