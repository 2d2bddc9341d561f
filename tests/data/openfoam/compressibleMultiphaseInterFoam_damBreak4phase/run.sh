#!/bin/bash
# compressibleMultiphaseInterFoam laminar damBreak4phase (OpenFOAM v1912, Debian package), one core.
# Source: $TUTORIALS/multiphase/compressibleMultiphaseInterFoam/laminar/damBreak4phase
# Changes vs tutorial: endTime 10 -> 0.4 s (writeInterval 0.05 s as in the tutorial: 8 written times).
# Phases water, oil, mercury, air (constant/thermophysicalProperties.<phase>). Mesh: block counts
#   halved in blockMeshDict (lib.sh coarsen_damBreak: 2268 -> 592 hex cells, to keep the fixtures under 30 MB).
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
make_work "$TUTORIALS/multiphase/compressibleMultiphaseInterFoam/laminar/damBreak4phase"
control endTime 0.4
coarsen_damBreak
prepare_mesh_and_fields
run_logged compressibleMultiphaseInterFoam
cut_down "$HERE"
rm -rf "$WORK"
