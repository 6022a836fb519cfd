#!/usr/bin/env bash
# Run a command against a throwaway PostgreSQL cluster:
#
#   scripts/with-postgres.sh CMD [ARGS...]
#
# initdb in a new temporary directory (under $TMPDIR, default /tmp), a server that listens only on
# a unix socket in that directory (no TCP port, so nothing to collide with), and CMD run with
# JPAL_DATABASE_URL naming the cluster's `postgres` database as the role `jpal` (a superuser, so
# the tests can create and drop a database per test). However this script ends, the server is
# stopped and the directory deleted; its exit status is CMD's.
#
# As root the cluster runs as the `postgres` user, since initdb refuses to run as root. PG_BIN
# points at another PostgreSQL bin directory. The cluster is for tests only: fsync is off (the
# tests kill `jpal serve`, never PostgreSQL, so a commit PostgreSQL acknowledged stays visible).
set -euo pipefail

if [ $# -eq 0 ]; then
  echo "usage: $0 CMD [ARGS...]" >&2
  exit 2
fi

newest_bin() {
  if command -v initdb >/dev/null 2>&1; then
    dirname "$(command -v initdb)"
  else
    find /usr/lib/postgresql -mindepth 2 -maxdepth 2 -name bin -type d 2>/dev/null | sort -V | tail -n 1
  fi
}
bin=${PG_BIN:-$(newest_bin)}
if [ ! -x "$bin/initdb" ] || [ ! -x "$bin/pg_ctl" ]; then
  echo "$0: PostgreSQL's initdb and pg_ctl are missing: apt-get install postgresql (or set PG_BIN)" >&2
  exit 1
fi

dir=$(mktemp -d "${TMPDIR:-/tmp}/jpal-pg.XXXXXX")
owner=()
if [ "$(id -u)" -eq 0 ]; then
  if ! id postgres >/dev/null 2>&1; then
    echo "$0: running as root needs the postgres user (apt-get install postgresql creates it)" >&2
    rm -rf "$dir"
    exit 1
  fi
  chown postgres "$dir"
  owner=(runuser -u postgres --)
fi

stop_cluster() {
  if [ -f "$dir/data/postmaster.pid" ]; then
    "${owner[@]}" "$bin/pg_ctl" -D "$dir/data" -m immediate -w stop >/dev/null 2>&1 || true
  fi
  rm -rf "$dir"
}
trap stop_cluster EXIT
trap 'exit 130' INT
trap 'exit 143' TERM HUP

"${owner[@]}" "$bin/initdb" -D "$dir/data" -U jpal --auth=trust -E UTF8 --no-locale >"$dir/initdb.log" 2>&1 || {
  cat "$dir/initdb.log" >&2
  exit 1
}
cat >>"$dir/data/postgresql.conf" <<EOF
listen_addresses = ''
unix_socket_directories = '$dir'
fsync = off
full_page_writes = off
synchronous_commit = off
max_connections = 200
EOF
"${owner[@]}" "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 start >/dev/null || {
  cat "$dir/server.log" >&2
  exit 1
}

export JPAL_DATABASE_URL="postgresql+psycopg://jpal@/postgres?host=$dir"
echo "with-postgres: JPAL_DATABASE_URL=$JPAL_DATABASE_URL" >&2
"$@"
