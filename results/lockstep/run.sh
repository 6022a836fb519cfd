#!/usr/bin/env bash
# The batched numerics (jpal simulate --lockstep K, K = $LOCKSTEP, default 16) over the
# conservative Table 1's trials, here (results/run-table1.sh); compare.py then sets each against
# the default numerics' run in results/table1. ALGORITHMS="jpal-ha" (the default) runs one
# algorithm; "parenting jpal jpal-ha" is Table 1.
ALGORITHMS=${ALGORITHMS:-jpal-ha} exec "$(dirname "$0")/../run-table1.sh" lockstep --lockstep "${LOCKSTEP:-16}"
