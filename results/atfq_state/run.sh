#!/usr/bin/env bash
# Reproduces results/atfq_state: the relaxed JPAL-HA row (1000 trials) with --atfq-state current and
# recorded (the latter must equal results/table1/jpal-ha-relaxed.csv trial for trial), and the
# conservative Table 1 (3 algorithms x 1000 trials) with --atfq-state current; seed 2024, 2 workers,
# as results/table1/run.sh. Wall times go to times.txt.
set -euo pipefail
cd "$(dirname "$0")"
JPAL=${JPAL:-$(cd ../.. && pwd)/.venv/bin/jpal}
timed() {  # timed NAME ARGS...: one simulate run, its JSON report in NAME.json, trials in NAME.csv
  local name=$1 started
  shift
  started=$(date +%s)
  "$JPAL" simulate "$@" --seed 2024 --workers 2 --no-progress --format json --out "$name.csv" > "$name.json"
  echo "$name $(( $(date +%s) - started )) s" | tee -a times.txt
}
: > times.txt
timed jpal-ha-relaxed-current --algorithm jpal-ha --setting relaxed --trials 1000 --atfq-state current
for alg in parenting jpal jpal-ha; do
  timed "$alg-conservative-current" --algorithm "$alg" --setting conservative --trials 1000 --atfq-state current
done
timed jpal-ha-relaxed-recorded --algorithm jpal-ha --setting relaxed --trials 1000 --atfq-state recorded
