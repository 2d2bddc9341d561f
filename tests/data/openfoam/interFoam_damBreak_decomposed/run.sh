#!/bin/bash
# Storage form: decomposed only. interFoam laminar damBreak as in ../interFoam_damBreak (endTime 0.4 s),
# on a coarser mesh (blockMesh cell counts halved: 592 hex cells, to keep the fixture small), decomposed
# into 2 processors (simple, 2 x 1 x 1) and run in parallel (mpirun -np 2): the written times exist only
# in processor0/ and processor1/; the top level keeps constant/polyMesh and 0/ (the initial fields, as a
# parallel run leaves them), nothing reconstructed.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
damBreak_base
coarsen_damBreak
run_logged blockMesh
run_logged setFields
run_parallel 2 interFoam
cut_down "$HERE"
rm -rf "$WORK"
