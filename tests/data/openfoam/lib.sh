# Shared steps of the fixtures' run.sh scripts (sourced, not run). OpenFOAM v1912, Debian packages:
#   apt-get install -y openfoam openfoam-examples
# A run.sh copies one tutorial into a scratch folder, shortens it, runs it on one core, and copies
# the files a bubble reader needs into its own folder (cut_down). Fields are copied byte for byte
# as the solver wrote them; nothing here edits a field.

set -e
source /usr/share/openfoam/etc/bashrc >/dev/null 2>&1 || true   # Debian: binaries in /usr/bin; bashrc sets WM_PROJECT_DIR (etc/controlDict)
TUTORIALS=/usr/share/doc/openfoam-examples/examples

# Fields a bubble reader uses, as an extended regex on the file name (run.sh may add KEEP_EXTRA,
# for example species fields such as H2O.gas). *.orig copies are setFields inputs, not output.
KEEP_FIELDS='^(alpha\.[^.]+|U|U\.[^.]+|p|p_rgh|T|T\.[^.]+|Y\.[^.]+|d|d\.[^.]+|kappai\.[^.]+)(\.gz)?$'
# Dropped although KEEP_FIELDS matches: time averages written by fieldAverage function objects
# (U.airMean, alpha.airPrime2Mean) and setFields inputs (*.orig).
DROP_FIELDS='(Mean|Prime2Mean)(\.gz)?$|\.orig$'

# Time-folder names: 0, 1e-05, 0.05, 12 (not constant/system/processor*).
TIME_DIR='^[-+]?[0-9.]+([eE][-+]?[0-9]+)?$'

# make_work SRC: copy tutorial folder SRC (0 or 0.orig, constant, system) into a fresh scratch
# folder, gunzip what Debian gzipped, and cd there. 0.orig becomes 0, as the tutorials' Allrun do.
make_work() {
    WORK=$(mktemp -d /tmp/ofcase.XXXXXX)
    cp -r "$1"/. "$WORK"/
    cd "$WORK"
    find . -name '*.gz' -exec gunzip -f {} +          # Debian gzips some tutorial files
    if [ -d 0.orig ] && [ ! -d 0 ]; then cp -r 0.orig 0; fi
    rm -f Allrun* Allclean
}

# set_entry FILE KEY VALUE: set a top-level entry "KEY value;" that FILE has at the start of a line.
# sed, not foamDictionary: foamDictionary rewrites the whole file and expands its #sinclude and
# $macros, and the fixtures keep the tutorials' dictionaries as they are apart from the one entry.
set_entry() {
    grep -Eq "^$2[[:space:]]" "$1" || { echo "$1 has no entry $2" >&2; return 1; }
    sed -i -E "s/^($2[[:space:]]+).*/\1$3;/" "$1"    # keeps the column the value starts in
}

# control KEY VALUE: set one entry of system/controlDict.
control() {
    set_entry system/controlDict "$1" "$2"
}

# run_logged APP [ARGS]: run one application on one core under nice, log in log.APP, CPU time in log.time.APP.
run_logged() {
    local app=$1
    nice -n 10 /usr/bin/time -f "%e s wall, %U s user, %S s sys, %M kB max" -o "log.time.$app" "$@" >"log.$app" 2>&1 \
        || { echo "$app failed, see $WORK/log.$app" >&2; tail -20 "log.$app" >&2; return 1; }
    echo "$app: $(cat "log.time.$app")"
}

# copy_time SRC_TIME DST_TIME: copy the fields a bubble reader uses from one time folder to another
# (not uniform/: the time's value is its folder name, and the function objects' state is not needed).
copy_time() {
    local src=$1 dst=$2 name
    mkdir -p "$dst"
    for f in "$src"/*; do
        name=$(basename "$f")
        if [ -f "$f" ] && { echo "$name" | grep -Eq "$KEEP_FIELDS" || { [ -n "$KEEP_EXTRA" ] && echo "$name" | grep -Eq "$KEEP_EXTRA"; }; } \
            && ! echo "$name" | grep -Eq "$DROP_FIELDS"; then
            cp -p "$f" "$dst/"
        fi
    done
    if [ -d "$src/polyMesh" ]; then cp -rp "$src/polyMesh" "$dst/"; fi    # a mesh written at a time (moving or refined meshes)
    # p_rgh = p - rho g.h holds nothing a bubble reader needs where p is there: kept only in the
    # times without p (0/ of the VOF tutorials), to keep the fixtures small.
    if [ -n "$(ls "$dst" | grep -E '^p(\.gz)?$')" ]; then rm -f "$dst/p_rgh" "$dst/p_rgh.gz"; fi
    # The compressible VOF solvers write T.<phase> beside T with T's internal field (only the
    # boundary values differ): kept only where there is no T (the Euler solvers' phase temperatures).
    if [ -n "$(ls "$dst" | grep -E '^T(\.gz)?$')" ]; then find "$dst" -maxdepth 1 -name 'T.*' ! -name T.gz -delete; fi
}

# copy_case SRC DST: system dictionaries, constant/ (dictionaries and polyMesh, not sets), all times.
copy_case() {
    local src=$1 dst=$2 t
    mkdir -p "$dst/system" "$dst/constant"
    for f in controlDict fvSchemes fvSolution decomposeParDict; do
        if [ -f "$src/system/$f" ]; then cp -p "$src/system/$f" "$dst/system/"; fi
    done
    for f in "$src"/constant/*; do
        if [ -f "$f" ]; then cp -p "$f" "$dst/constant/"; fi
    done
    if [ -d "$src/constant/polyMesh" ]; then
        mkdir -p "$dst/constant/polyMesh"
        find "$src/constant/polyMesh" -maxdepth 1 -type f -exec cp -p {} "$dst/constant/polyMesh/" \;
    fi
    for t in "$src"/*/; do
        t=$(basename "$t")
        if echo "$t" | grep -Eq "$TIME_DIR"; then copy_time "$src/$t" "$dst/$t"; fi
    done
}

# cut_down DEST: replace DEST's content (all but run.sh) with the cut-down case from $WORK,
# processor*/ folders included.
cut_down() {
    local dest=$1 p
    find "$dest" -mindepth 1 -maxdepth 1 ! -name run.sh -exec rm -rf {} +
    copy_case "$WORK" "$dest"
    for p in "$WORK"/processor*/; do
        [ -d "$p" ] || continue
        p=$(basename "$p")
        copy_case "$WORK/$p" "$dest/$p"
        rm -rf "$dest/$p/system"                      # processor folders hold no system/
    done
    echo "$dest: $(du -sh "$dest" | cut -f1), times: $(ls "$dest" | grep -Ec "$TIME_DIR")"
}

# restore_orig: copy each 0/NAME.orig over 0/NAME, as the tutorials' Allrun do before setFields.
restore_orig() {
    local f
    for f in 0/*.orig; do
        [ -f "$f" ] && cp "$f" "${f%.orig}"
    done
    return 0
}

# prepare_mesh_and_fields: blockMesh, then setFields where the tutorial has a setFieldsDict.
prepare_mesh_and_fields() {
    run_logged blockMesh
    if [ -f system/setFieldsDict ]; then run_logged setFields; fi
}

# run_parallel N APP: decompose into N processor folders (system/decomposeParDict, method simple,
# N x 1 x 1) and run APP on N MPI ranks; logs as run_logged.
run_parallel() {
    local n=$1 app=$2
    set_entry system/decomposeParDict numberOfSubdomains "$n"
    set_entry system/decomposeParDict method simple
    grep -Eq '^[[:space:]]+n[[:space:]]+\(' system/decomposeParDict || { echo "decomposeParDict has no n (..)" >&2; return 1; }
    sed -i -E "s/^([[:space:]]+n[[:space:]]+)\(.*\);/\1($n 1 1);/" system/decomposeParDict
    run_logged decomposePar
    # --allow-run-as-root: build machines and containers often run as root; harmless otherwise.
    nice -n 10 /usr/bin/time -f "%e s wall, %U s user, %S s sys, %M kB max" -o "log.time.$app" \
        mpirun --allow-run-as-root --oversubscribe -np "$n" "$app" -parallel >"log.$app" 2>&1 \
        || { echo "$app failed, see $WORK/log.$app" >&2; tail -20 "log.$app" >&2; return 1; }
    echo "$app (mpirun -np $n): $(cat "log.time.$app")"
}

# damBreak_base: the interFoam laminar damBreak tutorial as in interFoam_damBreak (endTime 0.4 s),
# copied into $WORK, mesh and fields not yet made. The storage-form fixtures start from it.
damBreak_base() {
    make_work "$TUTORIALS/multiphase/interFoam/laminar/damBreak/damBreak"
    cp 0/alpha.water.orig 0/alpha.water
    control endTime 0.4
}

# block_counts FROM TO: the block cell counts FROM of system/blockMeshDict become TO (a coarser mesh,
# to keep the fixtures small); a dictionary without FROM stops the run (the tutorial has changed).
block_counts() {
    grep -qF "$1" system/blockMeshDict || { echo "blockMeshDict has no $1" >&2; return 1; }
    sed -i -e "s/$1/$2/" system/blockMeshDict
}

# coarsen_damBreak: halve the damBreak blockMesh cell counts in x and y (2268 -> 592 hex cells; the
# 4-cell obstacle column becomes 2), for the fixtures that store a case twice or three times.
coarsen_damBreak() {
    sed -i -e 's/(23 8 1)/(12 4 1)/' -e 's/(19 8 1)/(10 4 1)/' -e 's/(23 42 1)/(12 21 1)/' \
        -e 's/(4 42 1)/(2 21 1)/' -e 's/(19 42 1)/(10 21 1)/' system/blockMeshDict
}

# add_decomposeParDict: the bubbleColumn and depthCharge2D tutorials have no system/decomposeParDict;
# give them the interFoam laminar damBreak tutorial's (run_parallel then sets its entries).
add_decomposeParDict() {
    cp "$TUTORIALS/multiphase/interFoam/laminar/damBreak/damBreak/system/decomposeParDict" system/
}

# bubbleColumn_base: the twoPhaseEulerFoam laminar bubbleColumn tutorial (endTime 100 -> 4 s,
# writeInterval 1 -> 0.5 s: 8 written times) on a coarser mesh (25 x 75 x 1 -> 10 x 30 x 1 hex
# cells: 1875 -> 300), copied into $WORK, mesh and fields not yet made. The Euler-Euler
# storage-form fixtures start from it. (This tutorial, unlike reactingTwoPhaseEulerFoam's, has a
# uniform 0/alpha.air.orig, so setFields runs on any mesh; the reacting one's 0/alpha.air holds
# 1875 values.)
bubbleColumn_base() {
    make_work "$TUTORIALS/multiphase/twoPhaseEulerFoam/laminar/bubbleColumn"
    restore_orig
    control endTime 4
    control writeInterval 0.5
    block_counts '(25 75 1)' '(10 30 1)'
}

# depthCharge2D_base: the compressibleInterFoam laminar depthCharge2D tutorial as in
# compressibleInterFoam_depthCharge2D (endTime 0.08 s, writeInterval 0.01 s: 8 written times) on a
# coarser mesh (80 x 160 x 1 -> 20 x 40 x 1 hex cells: 12800 -> 800), copied into $WORK, mesh and
# fields not yet made. The compressible VOF storage-form fixtures start from it.
depthCharge2D_base() {
    make_work "$TUTORIALS/multiphase/compressibleInterFoam/laminar/depthCharge2D"
    control endTime 0.08
    block_counts '(80 160 1)' '(20 40 1)'
}
