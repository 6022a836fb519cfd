#!/usr/bin/env bash
# make test's two pytest passes side by side: the whole suite on SQLite (`make unit`, printed as it
# runs) and, beside it, every test that touches a database on PostgreSQL (`make unit-postgres`,
# printed when both are done, its screenshots in test-output/postgres). Each pass is mostly one
# process busy on one core (pytest, now and then a server or a browser that it waits on), so on the
# 2-core machines the pair takes about as long as the longer pass instead of their sum. The exit
# status is non-zero if either pass failed.
set -uo pipefail
cd "$(dirname "$0")/.."
MAKE=${MAKE:-make}
log=$(mktemp)
JPAL_TEST_OUTPUT="$PWD/test-output/postgres" "$MAKE" --no-print-directory unit-postgres >"$log" 2>&1 &
postgres=$!
trap 'kill "$postgres" 2>/dev/null; rm -f "$log"' EXIT
sqlite_status=0
"$MAKE" --no-print-directory unit || sqlite_status=$?
postgres_status=0
wait "$postgres" || postgres_status=$?
echo "---- make unit-postgres (ran beside make unit) ----"
cat "$log"
echo "make unit: exit $sqlite_status; make unit-postgres: exit $postgres_status"
[ "$sqlite_status" -eq 0 ] && [ "$postgres_status" -eq 0 ]
