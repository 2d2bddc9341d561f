#!/bin/bash
# Storage form: gzip-compressed ascii. twoPhaseEulerFoam laminar bubbleColumn as in
# ../twoPhaseEulerFoam_bubbleColumn_binary (lib.sh bubbleColumn_base: endTime 4 s, 8 written times,
# 10 x 30 x 1 = 300 hex cells), writeFormat ascii (the tutorial's), with writeCompression off -> on in
# controlDict: every field and mesh file the tools write is NAME.gz (0/ keeps the tutorial's plain files
# apart from alpha.air.gz, which setFields writes).
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
bubbleColumn_base
control writeCompression on
prepare_mesh_and_fields
run_logged twoPhaseEulerFoam
cut_down "$HERE"
rm -rf "$WORK"
