#!/bin/bash
# Storage form: gzip-compressed ascii. interFoam laminar damBreak as in ../interFoam_damBreak (endTime
# 0.4 s, 8 written times, 2268 hex cells), with writeCompression off -> on in controlDict: every field
# and mesh file the tools write is NAME.gz.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
damBreak_base
control writeCompression on
run_logged blockMesh
run_logged setFields
run_logged interFoam
cut_down "$HERE"
rm -rf "$WORK"
