#!/usr/bin/env bash
# Reproduces results/table1/*: the paper's Table 1 (conservative) and JPAL-HA relaxed, 1000 trials each.
set -euo pipefail
cd "$(dirname "$0")"
JPAL=${JPAL:-../../.venv/bin/jpal}
for alg in parenting jpal jpal-ha; do
  /usr/bin/time -f "%e s wall" $JPAL simulate --algorithm $alg --setting conservative --trials 1000 --seed 2024 \
    --workers 2 --no-progress --format json --out $alg-conservative.csv > $alg-conservative.json
done
/usr/bin/time -f "%e s wall" $JPAL simulate --algorithm jpal-ha --setting relaxed --trials 1000 --seed 2024 \
  --workers 2 --no-progress --format json --out jpal-ha-relaxed.csv > jpal-ha-relaxed.json
/usr/bin/time -f "%e s wall" $JPAL simulate --algorithm q-learning --trials 100 --seed 2024 \
  --workers 2 --no-progress --format json --out q-learning.csv > q-learning.json
