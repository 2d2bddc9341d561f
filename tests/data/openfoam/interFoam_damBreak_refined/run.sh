#!/bin/bash
# Mesh form: split hexes. interFoam laminar damBreak as in ../interFoam_damBreak (endTime 0.4 s, 8 written
# times), with the blockMesh cells in the lower left box (0 0) - (0.3 0.3) m (the water column and where
# it lands) split 2 x 2 in x and y by topoSet + refineMesh (2D: not in z), before setFields. Their
# unrefined neighbours keep one whole face against two half faces: polyhedra with hanging nodes, as
# snappyHexMesh's refinement makes them.
HERE=$(cd "$(dirname "$0")" && pwd)
source "$HERE/../lib.sh"
damBreak_base
cat > system/topoSetDict <<'DICT'
FoamFile { version 2.0; format ascii; class dictionary; object topoSetDict; }
actions
(
    { name refineRegion; type cellSet; action new; source boxToCell; box (0 0 -1) (0.3 0.3 1); }
);
DICT
cat > system/refineMeshDict <<'DICT'
FoamFile { version 2.0; format ascii; class dictionary; object refineMeshDict; }
set             refineRegion;
coordinateSystem global;
globalCoeffs    { tan1 (1 0 0); tan2 (0 1 0); }
directions      (tan1 tan2);    // in the plane only: the case is one cell thick (empty front and back)
useHexTopology  true;
geometricCut    false;
writeMesh       false;
DICT
run_logged blockMesh
run_logged topoSet
run_logged refineMesh -dict system/refineMeshDict -overwrite
run_logged setFields
run_logged interFoam
cut_down "$HERE"
rm -rf "$WORK"
