#!/bin/bash
# Storage form: gzip-compressed ascii. As ../compressibleInterFoam_depthCharge2D_ascii (800 cells, writeFormat
# ascii), with writeCompression off -> on in controlDict: every field and mesh file the tools write is
# NAME.gz (0/U stays the tutorial's plain file: setFields does not write it).
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
depthCharge2D_base
control writeFormat ascii
control writeCompression on
prepare_mesh_and_fields
run_logged compressibleInterFoam
cut_down "$HERE"
rm -rf "$WORK"
