#!/bin/bash
# Storage form: decomposed only. compressibleInterFoam laminar depthCharge2D as in
# ../compressibleInterFoam_depthCharge2D (lib.sh depthCharge2D_base: endTime 0.08 s, 8 written times,
# 20 x 40 x 1 = 800 hex cells, binary as the tutorial writes), decomposed into 2 processors (simple,
# 2 x 1 x 1; the tutorial has no decomposeParDict, lib.sh add_decomposeParDict copies the interFoam damBreak
# tutorial's) and run in parallel (mpirun -np 2): the written times exist only in processor0/ and
# processor1/; the top level keeps constant/polyMesh and 0/, nothing reconstructed.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
depthCharge2D_base
add_decomposeParDict
prepare_mesh_and_fields
run_parallel 2 compressibleInterFoam
cut_down "$HERE"
rm -rf "$WORK"
