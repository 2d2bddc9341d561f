#!/bin/bash
# Storage form: decomposed only. twoPhaseEulerFoam laminar bubbleColumn as in
# ../twoPhaseEulerFoam_bubbleColumn_binary (lib.sh bubbleColumn_base: endTime 4 s, 8 written times,
# 10 x 30 x 1 = 300 hex cells), writeFormat ascii (the tutorial's), decomposed into 2 processors (simple,
# 2 x 1 x 1; the tutorial has no decomposeParDict, lib.sh add_decomposeParDict copies the interFoam
# damBreak tutorial's) and run in parallel (mpirun -np 2): the written times exist only in processor0/
# and processor1/; the top level keeps constant/polyMesh and 0/, nothing reconstructed.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
bubbleColumn_base
add_decomposeParDict
prepare_mesh_and_fields
run_parallel 2 twoPhaseEulerFoam
cut_down "$HERE"
rm -rf "$WORK"
