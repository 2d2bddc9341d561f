#!/bin/bash
# Regenerate every fixture here from the OpenFOAM v1912 tutorials, one after the other (each run.sh
# works in its own scratch folder and replaces its fixture folder's content; a few minutes in all).
#   apt-get install -y openfoam openfoam-examples && tests/data/openfoam/run_all.sh
set -e
HERE=$(cd "$(dirname "$0")" && pwd)
for script in "$HERE"/*/run.sh; do
    echo "== $(basename "$(dirname "$script")")"
    "$script"
done
du -sh "$HERE"
