#!/usr/bin/env bash
# Build the app image where no image registry is reachable, against the engine in DOCKER_HOST
# (scripts/with-docker.sh starts one):
#
#   scripts/with-docker.sh scripts/build-image.sh [TAG]      (TAG default jpal-ha-lab:local)
#   scripts/build-image.sh --base                           (step 1 alone)
#
# 1. The base, JPAL_BASE_IMAGE (default jpal-base:<codename>), unless the engine has it: a minimal
#    debootstrap of the Debian release this machine runs (/etc/os-release) with python3 and
#    python3-venv, docs and package lists left out, imported with `docker import`. With
#    JPAL_BASE_TARBALL=FILE the root file system is read from FILE if it exists, else written
#    there for next time. The mirror is JPAL_DEBIAN_MIRROR (default http://deb.debian.org/debian).
# 2. The image, `docker build --network host` on that base: only the host's network reaches the
#    package registry. pip in the build sees what the host's pip is set up with: the CA bundle
#    (PIP_CERT, else Debian's bundle) as a BuildKit secret, a PIP_INDEX_URL or http(s)
#    PIP_EXTRA_INDEX_URL, and the local folder of wheels that holds torch's CPU build (found in
#    pip's find-links: PIP_FIND_LINKS or pip's configuration; JPAL_WHEELS=DIR names it), served to
#    the build on a free 127.0.0.1 port for its duration. Without that folder pip finds no
#    torch==2.13.0+cpu (the lock's pin) and the build stops.
set -euo pipefail
cd "$(dirname "$0")/.."
base_only=false
[ "${1:-}" != --base ] || { base_only=true; shift; }
tag=${1:-jpal-ha-lab:local}
DOCKER=${DOCKER:-docker}
# shellcheck disable=SC1091
codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")
base=${JPAL_BASE_IMAGE:-jpal-base:$codename}
work=$(mktemp -d "${TMPDIR:-/var/tmp}/jpal-image.XXXXXX")
server_pid=""

clean_up() {
  if [ -n "$server_pid" ]; then
    kill "$server_pid" 2>/dev/null || true
    wait "$server_pid" 2>/dev/null || true
  fi
  rm -rf "$work"
}
trap clean_up EXIT
trap 'exit 130' INT
trap 'exit 143' TERM HUP

root_file_system() {  # the base's root file system, as a tarball written to $1
  local root="$work/root"
  command -v debootstrap >/dev/null || { echo "$0: debootstrap is missing: apt-get install debootstrap" >&2; exit 1; }
  echo "build-image: debootstrap $codename (minbase, python3, python3-venv)" >&2
  # dpkg without an fsync per file while the throwaway tree is made (as mmdebstrap does); the
  # setting is removed again below
  mkdir -p "$root/etc/dpkg/dpkg.cfg.d"
  echo force-unsafe-io >"$root/etc/dpkg/dpkg.cfg.d/00-build-image-unsafe-io"
  debootstrap --variant=minbase --include=python3,python3-venv "$codename" "$root" \
    "${JPAL_DEBIAN_MIRROR:-http://deb.debian.org/debian}" >"$work/debootstrap.log" 2>&1 || {
    tail -n 30 "$work/debootstrap.log" >&2
    exit 1
  }
  # what serving never reads: package lists and caches, manuals, translations (copyrights stay)
  rm -rf "$root/etc/dpkg/dpkg.cfg.d/00-build-image-unsafe-io" "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/* "$root"/var/log/* \
    "$root"/usr/share/man "$root"/usr/share/info "$root"/usr/share/locale "$root"/usr/share/doc-base
  find "$root/usr/share/doc" -type f ! -name copyright -delete
  tar --numeric-owner -C "$root" -cf "$1" .
  rm -rf "$root"
}

if ! "$DOCKER" image inspect "$base" >/dev/null 2>&1; then
  tarball=${JPAL_BASE_TARBALL:-$work/base.tar}
  [ -s "$tarball" ] || root_file_system "$tarball"
  "$DOCKER" import \
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin LANG=C.UTF-8' \
    --change 'CMD ["/bin/bash"]' \
    --message "debootstrap --variant=minbase --include=python3,python3-venv $codename" \
    "$tarball" "$base" >/dev/null
  echo "build-image: imported $base ($SECONDS s)" >&2
fi
! $base_only || exit 0

local_wheels() {  # the first local find-links folder that holds a torch wheel
  local entry dir
  for entry in ${JPAL_WHEELS:-} ${PIP_FIND_LINKS:-} $(python3 -m pip config get global.find-links 2>/dev/null || true); do
    dir=${entry#file://}
    if [ -d "$dir" ] && compgen -G "$dir/torch-*.whl" >/dev/null; then
      echo "$dir"
      return
    fi
  done
}

build_args=(--build-arg "BASE=$base")
wheels=$(local_wheels)
if [ -n "$wheels" ]; then
  port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  python3 -m http.server --bind 127.0.0.1 --directory "$wheels" "$port" >"$work/wheels.log" 2>&1 &
  server_pid=$!
  build_args+=(--build-arg "PIP_FIND_LINKS=http://127.0.0.1:$port/")
  echo "build-image: the build finds $wheels at http://127.0.0.1:$port/" >&2
fi
[ -z "${PIP_INDEX_URL:-}" ] || build_args+=(--build-arg "PIP_INDEX_URL=$PIP_INDEX_URL")
extra=$(tr ' ' '\n' <<<"${PIP_EXTRA_INDEX_URL:-}" | grep -E '^https?://' | paste -sd ' ' || true)
[ -z "$extra" ] || build_args+=(--build-arg "PIP_EXTRA_INDEX_URL=$extra")
ca=${PIP_CERT:-/etc/ssl/certs/ca-certificates.crt}
[ ! -s "$ca" ] || build_args+=(--secret "id=ca,src=$ca")

DOCKER_BUILDKIT=1 "$DOCKER" build --progress plain --network host "${build_args[@]}" --tag "$tag" . 2>&1 |
  grep -v -E '^#[0-9]+ (sha256:|extracting|transferring)' || {
  echo "$0: docker build failed" >&2
  exit 1
}
echo "build-image: built $tag ($SECONDS s in all)" >&2
"$DOCKER" image ls "$tag"
