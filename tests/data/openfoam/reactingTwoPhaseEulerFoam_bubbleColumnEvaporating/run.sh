#!/bin/bash
# reactingTwoPhaseEulerFoam laminar/bubbleColumnEvaporating (OpenFOAM v1912, Debian package), one core.
# Source: $TUTORIALS/multiphase/reactingTwoPhaseEulerFoam/laminar/bubbleColumnEvaporating
# Changes vs tutorial: endTime 100 -> 2 s, writeInterval 1 -> 0.25 s (8 written times; this case costs
#   about twice the CPU per simulated second of the other bubble columns).
# Mesh: 25 x 75 x 1 -> 10 x 30 x 1 hex cells (1875 -> 300, to keep the fixture small; setFields fills
#   alpha.* from the tutorial's uniform 0/alpha.*.orig and its box, so it runs on any mesh). Gas is a multiComponentMixture of air and H2O: species mass fractions <species>.<phase> kept (H2O.gas, air.gas, ...).
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
KEEP_EXTRA='^(air|H2O|CO)\.(gas|liquid)$'   # species fields, names from constant/thermophysicalProperties.* (CO: 0/ of the tutorial has CO.gas too)
make_work "$TUTORIALS/multiphase/reactingTwoPhaseEulerFoam/laminar/bubbleColumnEvaporating"
restore_orig
control endTime 2
control writeInterval 0.25
block_counts '(25 75 1)' '(10 30 1)'
prepare_mesh_and_fields
run_logged reactingTwoPhaseEulerFoam
cut_down "$HERE"
rm -rf "$WORK"
