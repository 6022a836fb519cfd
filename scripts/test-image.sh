#!/usr/bin/env bash
# The image from scratch and its test, as CI runs them (`make test-image`, called by .ci/run):
# Debian's docker.io and debootstrap (installed when missing, as root), an engine of its own with
# an empty cache (scripts/with-docker.sh), the base and the image (scripts/build-image.sh), then
# tests/e2e/test_image.py with JPAL_REQUIRE_DOCKER=1, so that it cannot skip. The engine, its
# containers and its data are gone afterwards, however this ends. Prints the minutes it took.
set -euo pipefail
cd "$(dirname "$0")/.."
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
export JPAL_IMAGE=${JPAL_IMAGE:-jpal-ha-lab:local}
started=$(date +%s)
status=0
scripts/with-docker.sh bash -c 'scripts/build-image.sh "$JPAL_IMAGE" &&
  JPAL_REQUIRE_DOCKER=1 .venv/bin/pytest -q -p no:cacheprovider tests/e2e/test_image.py' || status=$?
seconds=$(($(date +%s) - started))
echo "test-image: base, image and test in $((seconds / 60)) min $((seconds % 60)) s (exit status $status)"
exit $status
