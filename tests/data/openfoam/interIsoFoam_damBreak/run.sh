#!/bin/bash
# interIsoFoam damBreak (OpenFOAM v1912, Debian package), one core.
# Source: $TUTORIALS/multiphase/interIsoFoam/damBreak
# Changes vs tutorial: endTime 2 -> 0.4 s, writeInterval 0.02 -> 0.05 s (8 written times);
#   mesh halved in x and y in blockMeshDict (9072 -> 2268 hex cells, the interFoam damBreak mesh) to keep the fixture small.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
make_work "$TUTORIALS/multiphase/interIsoFoam/damBreak"
control endTime 0.4
control writeInterval 0.05
sed -i -e 's/(46 16 1)/(23 8 1)/' -e 's/(38 16 1)/(19 8 1)/' -e 's/(46 84 1)/(23 42 1)/' \
    -e 's/(8 84 1)/(4 42 1)/' -e 's/(38 84 1)/(19 42 1)/' system/blockMeshDict
prepare_mesh_and_fields
run_logged interIsoFoam
cut_down "$HERE"
rm -rf "$WORK"
