#!/usr/bin/env bash
# make test's two pytest passes side by side: the whole suite on SQLite (`make unit`, printed as it
# runs) and, beside it, every test that touches a database on PostgreSQL (`make unit-postgres`,
# printed when both are done, its screenshots in test-output/postgres). Each pass is mostly one
# process busy on one core (pytest, now and then a server or a browser that it waits on), so on the
# 2-core machines the pair takes about as long as the longer pass instead of their sum. The exit
# status is non-zero if either pass failed.
#
# AFTER_POSTGRES_PASS names scripts to run, one after the other, in the PostgreSQL pass's lane once
# it is done (.ci/run puts scripts/test-image.sh there): that pass ends several minutes before the
# SQLite one, and those minutes of a core would otherwise stand idle. Scripts, not make targets:
# a target that depends on install-dev would reinstall the checkout, and with it .venv/bin/jpal,
# under the SQLite pass's feet. They run whether the pass passed or not; any failure fails the lane.
set -uo pipefail
cd "$(dirname "$0")/.."
MAKE=${MAKE:-make}
AFTER_POSTGRES_PASS=${AFTER_POSTGRES_PASS:-}
log=$(mktemp)
postgres_lane() {
  local status=0 script
  JPAL_TEST_OUTPUT="$PWD/test-output/postgres" "$MAKE" --no-print-directory unit-postgres || status=$?
  echo "make unit-postgres: exit $status ($SECONDS s after make test's passes began)"
  for script in $AFTER_POSTGRES_PASS; do
    echo "---- $script (after make unit-postgres, beside make unit) ----"
    "$script" || status=$?
    echo "$script: lane status $status ($SECONDS s after make test's passes began)"
  done
  return "$status"
}
postgres_lane >"$log" 2>&1 &
postgres=$!
trap 'kill "$postgres" 2>/dev/null; rm -f "$log"' EXIT
sqlite_status=0
"$MAKE" --no-print-directory unit || sqlite_status=$?
echo "make unit: exit $sqlite_status ($SECONDS s)"
postgres_status=0
wait "$postgres" || postgres_status=$?
echo "---- make unit-postgres${AFTER_POSTGRES_PASS:+, then $AFTER_POSTGRES_PASS} (ran beside make unit) ----"
cat "$log"
echo "make unit: exit $sqlite_status; the PostgreSQL lane: exit $postgres_status"
[ "$sqlite_status" -eq 0 ] && [ "$postgres_status" -eq 0 ]
