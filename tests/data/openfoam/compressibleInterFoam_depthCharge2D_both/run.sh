#!/bin/bash
# Storage form: decomposed and reconstructed. As ../compressibleInterFoam_depthCharge2D_decomposed (800 cells,
# binary, 2 processors, mpirun -np 2), then reconstructPar: every time is in processor0/, processor1/ and at
# the top level.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
depthCharge2D_base
add_decomposeParDict
prepare_mesh_and_fields
run_parallel 2 compressibleInterFoam
run_logged reconstructPar
cut_down "$HERE"
rm -rf "$WORK"
