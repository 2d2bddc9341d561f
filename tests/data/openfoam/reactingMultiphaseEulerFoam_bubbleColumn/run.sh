#!/bin/bash
# reactingMultiphaseEulerFoam laminar/bubbleColumn (OpenFOAM v1912, Debian package), one core.
# Source: $TUTORIALS/multiphase/reactingMultiphaseEulerFoam/laminar/bubbleColumn
# Changes vs tutorial: endTime 100 -> 4 s, writeInterval 10 -> 0.5 s (8 written times).
# Mesh: 25 x 75 x 1 hex cells (unchanged).
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
make_work "$TUTORIALS/multiphase/reactingMultiphaseEulerFoam/laminar/bubbleColumn"
restore_orig
control endTime 4
control writeInterval 0.5
prepare_mesh_and_fields
run_logged reactingMultiphaseEulerFoam
cut_down "$HERE"
rm -rf "$WORK"
