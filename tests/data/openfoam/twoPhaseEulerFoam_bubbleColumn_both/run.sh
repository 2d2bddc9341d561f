#!/bin/bash
# Storage form: decomposed and reconstructed. As ../twoPhaseEulerFoam_bubbleColumn_decomposed (300 cells,
# 2 processors, mpirun -np 2), then reconstructPar: every time is in processor0/, processor1/ and at the
# top level.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
bubbleColumn_base
add_decomposeParDict
prepare_mesh_and_fields
run_parallel 2 twoPhaseEulerFoam
run_logged reconstructPar
cut_down "$HERE"
rm -rf "$WORK"
