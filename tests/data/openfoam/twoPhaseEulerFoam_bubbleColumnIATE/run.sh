#!/bin/bash
# twoPhaseEulerFoam laminar/bubbleColumnIATE (OpenFOAM v1912, Debian package), one core.
# Source: $TUTORIALS/multiphase/twoPhaseEulerFoam/laminar/bubbleColumnIATE
# Changes vs tutorial: endTime 100 -> 4 s, writeInterval 1 -> 0.5 s (8 written times).
# Mesh: 25 x 75 x 1 hex cells (blockMesh, unchanged). Air bubble diameter by IATE: kappai.air and d.air fields.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
make_work "$TUTORIALS/multiphase/twoPhaseEulerFoam/laminar/bubbleColumnIATE"
restore_orig
control endTime 4
control writeInterval 0.5
prepare_mesh_and_fields
run_logged twoPhaseEulerFoam
cut_down "$HERE"
rm -rf "$WORK"
