#!/usr/bin/env bash
# The compiled numerics (jpal simulate --numerics compiled) over the conservative Table 1's trials, here
# (results/run-table1.sh). ALGORITHMS="jpal-ha" runs one algorithm.
exec "$(dirname "$0")/../run-table1.sh" compiled --numerics compiled
