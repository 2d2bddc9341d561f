#!/bin/bash
# Mesh form: polyhedral. compressibleInterFoam laminar depthCharge3D (OpenFOAM v1912, Debian package).
# Source: $TUTORIALS/multiphase/compressibleInterFoam/laminar/depthCharge3D
# Changes vs tutorial: mesh (80 160 80) -> (10 20 10) in blockMeshDict (2000 hex cells; the charge,
#   radius 0.1 m, is then only a few cells across), turned into its dual by polyDualMesh (one
#   polyhedral cell per point: 2541 cells) before setFields; endTime 0.5 -> 0.08 s (writeInterval
#   0.01 s as in the tutorial: 8 written times); run serially on one core (the tutorial runs in parallel).
# The tutorial writes binary (writeFormat binary), kept.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
make_work "$TUTORIALS/multiphase/compressibleInterFoam/laminar/depthCharge3D"
rm -rf 0                                   # fields are made for the dual mesh, after polyDualMesh
control endTime 0.08
block_counts '(80 160 80)' '(10 20 10)'
run_logged blockMesh
run_logged polyDualMesh 70 -overwrite      # 70: feature angle (degrees) kept as edges of the dual
cp -r 0.orig 0
run_logged setFields
run_logged compressibleInterFoam
cut_down "$HERE"
rm -rf "$WORK"
