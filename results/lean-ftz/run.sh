#!/usr/bin/env bash
# The lean-ftz numerics (jpal simulate --numerics lean-ftz) over the conservative Table 1's trials (seed
# 2024, 1000 trials, 2 worker processes): per-trial CSVs and JSON reports here, wall times to
# times.txt. results/lockstep/compare.py results/lean-ftz then sets each against the default
# numerics' run in results/table1. ALGORITHMS="jpal-ha" runs one algorithm.
set -euo pipefail
cd "$(dirname "$0")"
JPAL=${JPAL:-$(cd ../.. && pwd)/.venv/bin/jpal}
started_all=$(date +%s)
for alg in ${ALGORITHMS:-parenting jpal jpal-ha}; do
  started=$(date +%s)
  "$JPAL" simulate --algorithm "$alg" --setting conservative --trials 1000 --numerics lean-ftz \
    --seed 2024 --workers 2 --no-progress --format json --out "$alg-conservative.csv" > "$alg-conservative.json"
  echo "$alg-conservative $(( $(date +%s) - started )) s" | tee -a times.txt
done
echo "total $(( $(date +%s) - started_all )) s" | tee -a times.txt
