#!/bin/bash
# compressibleInterFoam laminar depthCharge2D (OpenFOAM v1912, Debian package), one core.
# Source: $TUTORIALS/multiphase/compressibleInterFoam/laminar/depthCharge2D
# Changes vs tutorial (lib.sh depthCharge2D_base): endTime 0.5 -> 0.08 s (writeInterval 0.01 s as in the
#   tutorial: 8 written times); mesh (80 160 1) -> (20 40 1) in blockMeshDict (12800 -> 800 hex cells) to
#   keep the run and fixture small (and the storage forms _ascii, _gz, _decomposed, _both beside it).
# The tutorial writes binary (writeFormat binary), kept.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
depthCharge2D_base
prepare_mesh_and_fields
run_logged compressibleInterFoam
cut_down "$HERE"
rm -rf "$WORK"
