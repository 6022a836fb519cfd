#!/usr/bin/env bash
# The image from scratch and its test, as CI runs them (`make test-image`, called by .ci/run):
# Debian's docker.io and debootstrap (installed when missing, as root), an engine of its own with
# an empty cache (scripts/with-docker.sh; on a tmpfs when there is memory to spare), the base and
# the image (scripts/build-image.sh) with the test's PostgreSQL image built beside the app image,
# then tests/e2e/test_image.py with JPAL_REQUIRE_DOCKER=1, so that it cannot skip. The engine, its
# containers and its data are gone afterwards, however this ends. Prints the minutes it took.
set -euo pipefail
cd "$(dirname "$0")/.."
export JPAL_IMAGE=${JPAL_IMAGE:-jpal-ha-lab:local}
# shellcheck disable=SC1091
export JPAL_BASE_IMAGE=${JPAL_BASE_IMAGE:-jpal-base:$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")}
POSTGRES_IMAGE=jpal-test-postgres:15 # tests/e2e/test_image.py builds it if it is missing

if [ "${1:-}" = --in-engine ]; then # run by scripts/with-docker.sh, below
  scripts/build-image.sh --base
  # the PostgreSQL image (apt-get) while pip fills the app image: each waits on the network a lot
  log=$(mktemp)
  "$DOCKER" build --quiet --network host --build-arg "BASE=$JPAL_BASE_IMAGE" --tag "$POSTGRES_IMAGE" \
    tests/e2e/postgres >"$log" 2>&1 &
  postgres_build=$!
  scripts/build-image.sh "$JPAL_IMAGE"
  wait "$postgres_build" || { cat "$log" >&2; exit 1; }
  rm -f "$log"
  echo "test-image: images built ($SECONDS s)"
  JPAL_REQUIRE_DOCKER=1 exec .venv/bin/pytest -q -p no:cacheprovider --durations=0 tests/e2e/test_image.py
fi

need=()
[ -x /usr/sbin/dockerd ] || need+=(docker.io)
command -v debootstrap >/dev/null || need+=(debootstrap)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null; then
    echo "make test-image needs: apt-get install ${need[*]} (as root: dockerd and debootstrap need root)" >&2
    exit 1
  fi
  echo "Installing the Debian packages make test-image needs: ${need[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
# The engine's data in memory (1.7 GB at the end: base, both images, build cache) where 10 GiB
# are free: no disk writes, and no minutes spent deleting the layers afterwards (about 2 on this
# disk); JPAL_DOCKER_TMPFS= (empty) keeps it on disk.
if [ -z "${JPAL_DOCKER_TMPFS+set}" ] && [ "$(awk '/MemAvailable/ {print $2}' /proc/meminfo)" -ge $((10 * 1024 * 1024)) ]; then
  export JPAL_DOCKER_TMPFS=6g
fi
started=$(date +%s)
status=0
scripts/with-docker.sh "$0" --in-engine || status=$?
seconds=$(($(date +%s) - started))
echo "test-image: base, images, test and clean-up in $((seconds / 60)) min $((seconds % 60)) s (exit status $status)"
exit $status
