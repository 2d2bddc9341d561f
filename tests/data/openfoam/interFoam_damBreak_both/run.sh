#!/bin/bash
# Storage form: decomposed and reconstructed. As ../interFoam_damBreak_decomposed (592 cells, 2 processors,
# mpirun -np 2), then reconstructPar: every time is in processor0/, processor1/ and at the top level.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
damBreak_base
coarsen_damBreak
run_logged blockMesh
run_logged setFields
run_parallel 2 interFoam
run_logged reconstructPar
cut_down "$HERE"
rm -rf "$WORK"
