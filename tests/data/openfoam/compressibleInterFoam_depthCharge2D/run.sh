#!/bin/bash
# compressibleInterFoam laminar depthCharge2D (OpenFOAM v1912, Debian package), one core.
# Source: $TUTORIALS/multiphase/compressibleInterFoam/laminar/depthCharge2D
# Changes vs tutorial: endTime 0.5 -> 0.08 s (writeInterval 0.01 s as in the tutorial: 8 written times);
#   mesh (80 160 1) -> (40 80 1) in blockMeshDict (12800 -> 3200 hex cells) to keep the run and fixture small.
# The tutorial writes binary (writeFormat binary), kept.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
make_work "$TUTORIALS/multiphase/compressibleInterFoam/laminar/depthCharge2D"
control endTime 0.08
sed -i -e 's/(80 160 1)/(40 80 1)/' system/blockMeshDict
prepare_mesh_and_fields
run_logged compressibleInterFoam
cut_down "$HERE"
rm -rf "$WORK"
