#!/usr/bin/env bash
# The lean-ftz numerics (jpal simulate --numerics lean-ftz) over the conservative Table 1's trials,
# here (results/run-table1.sh). ALGORITHMS="jpal-ha" runs one algorithm.
exec "$(dirname "$0")/../run-table1.sh" lean-ftz --numerics lean-ftz
