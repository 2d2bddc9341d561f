#!/bin/bash
# Storage form: binary. twoPhaseEulerFoam laminar bubbleColumn (OpenFOAM v1912, Debian package), one
# core. Source: $TUTORIALS/multiphase/twoPhaseEulerFoam/laminar/bubbleColumn
# Changes vs tutorial (lib.sh bubbleColumn_base): endTime 100 -> 4 s, writeInterval 1 -> 0.5 s (8 written
# times); mesh 25 x 75 x 1 -> 10 x 30 x 1 hex cells in blockMeshDict (1875 -> 300, to keep the fixture
# small); writeFormat ascii -> binary in controlDict: mesh and written fields are binary.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
bubbleColumn_base
control writeFormat binary
prepare_mesh_and_fields
run_logged twoPhaseEulerFoam
cut_down "$HERE"
rm -rf "$WORK"
