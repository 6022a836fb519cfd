#!/usr/bin/env bash
# The conservative Table 1's trials (seed 2024, 1000 trials, 2 worker processes) with the extra
# `jpal simulate` flags given after DIR, into results/DIR: per-trial CSVs and JSON reports, wall
# times appended to times.txt. results/lockstep/compare.py results/DIR then sets each against the
# default numerics' run in results/table1. ALGORITHMS picks the algorithms (default: all three).
#   results/run-table1.sh DIR [FLAG ...]      e.g. results/run-table1.sh lean --numerics lean
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: $0 DIR [jpal simulate flags ...]" >&2; exit 2; }
JPAL=${JPAL:-$(cd "$(dirname "$0")/.." && pwd)/.venv/bin/jpal}
cd "$(dirname "$0")/$1"
shift
started_all=$(date +%s)
for alg in ${ALGORITHMS:-parenting jpal jpal-ha}; do
  started=$(date +%s)
  "$JPAL" simulate --algorithm "$alg" --setting conservative --trials 1000 "$@" \
    --seed 2024 --workers 2 --no-progress --format json --out "$alg-conservative.csv" > "$alg-conservative.json"
  echo "$alg-conservative $(( $(date +%s) - started )) s" | tee -a times.txt
done
echo "total $(( $(date +%s) - started_all )) s" | tee -a times.txt
