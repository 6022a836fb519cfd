#!/usr/bin/env bash
# Reproduces results/table1: the paper's Table 1 (conservative, 3 algorithms x 1000 trials), JPAL-HA
# relaxed (1000 trials) and Q-learning (100), with 2 worker processes; wall times go to times.txt.
# The fast numerics (--numerics fast; jpal simulate's default is lean-ftz, results/lean-ftz);
# NUMERICS=exact reproduces results/table1/exact instead (the first release's numerics, bit for bit).
set -euo pipefail
cd "$(dirname "$0")"
JPAL=${JPAL:-$(cd ../.. && pwd)/.venv/bin/jpal}
FLAGS=(--numerics fast)
if [ "${NUMERICS:-fast}" = exact ]; then
  cd exact
  FLAGS=(--exact)
fi
timed() {  # timed NAME ARGS...: one simulate run, its JSON report in NAME.json, trials in NAME.csv
  local name=$1 started
  shift
  started=$(date +%s)
  "$JPAL" simulate "$@" --seed 2024 --workers 2 --no-progress --format json --out "$name.csv" > "$name.json"
  echo "$name $(( $(date +%s) - started )) s" | tee -a times.txt
}
: > times.txt
table1_started=$(date +%s)
for alg in parenting jpal jpal-ha; do
  timed "$alg-conservative" --algorithm "$alg" --setting conservative --trials 1000 "${FLAGS[@]}"
done
echo "table1-conservative-total $(( $(date +%s) - table1_started )) s" | tee -a times.txt
timed jpal-ha-relaxed --algorithm jpal-ha --setting relaxed --trials 1000 "${FLAGS[@]}"
timed q-learning --algorithm q-learning --trials 100
