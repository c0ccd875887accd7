#!/usr/bin/env bash
# Regenerates the branching house sets byte for byte (issue 32) from their generator seeds:
# tuning = seeds 1000-1007, report = seeds 2000-2009 (disjoint). Run from the repository root:
#   data/houses/branching/regenerate.sh [path/to/lgr]      (default: .venv/bin/lgr)
# then `git diff --stat data/houses/branching` shows nothing when the generator is unchanged.
set -euo pipefail
LGR="${1:-.venv/bin/lgr}"
here="$(dirname "$0")"
for seed in $(seq 1000 1007); do
  "$LGR" house generate --layout branching --seed "$seed" --out "$here/tuning/branching_s$seed.json"
done
for seed in $(seq 2000 2009); do
  "$LGR" house generate --layout branching --seed "$seed" --out "$here/report/branching_s$seed.json"
done
