#!/bin/bash
# Storage form: binary. interFoam laminar damBreak as in ../interFoam_damBreak (endTime 0.4 s, 8 written
# times, 2268 hex cells), with writeFormat ascii -> binary in controlDict (mesh and fields binary).
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
damBreak_base
control writeFormat binary
run_logged blockMesh
run_logged setFields
run_logged interFoam
cut_down "$HERE"
rm -rf "$WORK"
