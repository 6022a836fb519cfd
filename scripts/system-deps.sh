#!/usr/bin/env bash
# What `make test` needs from the system, before anything else runs: Python 3.11 with venv, Debian's
# chromium (the browser tests) and PostgreSQL's server binaries (the second pass; scripts/
# with-postgres.sh starts its own throwaway cluster). As root, the missing Debian packages are
# installed, PostgreSQL's without the system cluster the package would create and start; as anyone
# else, one line says what to install, and make stops.
set -euo pipefail
PYTHON="${PYTHON:-python3.11}"
need=()
command -v "$PYTHON" >/dev/null || need+=("$PYTHON" "$PYTHON-venv")
[ -x "${JPAL_CHROMIUM:-/usr/bin/chromium}" ] || need+=(chromium)
compgen -G "/usr/lib/postgresql/*/bin/initdb" >/dev/null || [ -n "${PG_BIN:-}" ] || need+=(postgresql)
[ ${#need[@]} -eq 0 ] && exit 0

if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null; then
  echo "make test needs: apt-get install ${need[*]} (as root; PostgreSQL's system cluster is not used)" >&2
  exit 1
fi
echo "Installing the Debian packages make test needs: ${need[*]}"
if [[ " ${need[*]} " == *" postgresql "* ]]; then
  mkdir -p /etc/postgresql-common/createcluster.d  # read by the package's createcluster.conf
  echo "create_main_cluster = false" >/etc/postgresql-common/createcluster.d/jpal-test.conf
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq "${need[@]}" >/dev/null
