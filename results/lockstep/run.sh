#!/usr/bin/env bash
# The batched numerics (jpal simulate --lockstep K) over the conservative Table 1's trials (seed
# 2024, 1000 trials, 2 worker processes), per-trial CSVs and JSON reports here, wall times to
# times.txt; compare.py then sets each against the default numerics' run in results/table1.
# ALGORITHMS="jpal-ha" (the default) runs one algorithm; "parenting jpal jpal-ha" is Table 1.
set -euo pipefail
cd "$(dirname "$0")"
JPAL=${JPAL:-$(cd ../.. && pwd)/.venv/bin/jpal}
LOCKSTEP=${LOCKSTEP:-16}
started_all=$(date +%s)
for alg in ${ALGORITHMS:-jpal-ha}; do
  started=$(date +%s)
  "$JPAL" simulate --algorithm "$alg" --setting conservative --trials 1000 --lockstep "$LOCKSTEP" \
    --seed 2024 --workers 2 --no-progress --format json --out "$alg-conservative.csv" > "$alg-conservative.json"
  echo "$alg-conservative $(( $(date +%s) - started )) s" | tee -a times.txt
done
echo "total $(( $(date +%s) - started_all )) s" | tee -a times.txt
