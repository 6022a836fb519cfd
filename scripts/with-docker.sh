#!/usr/bin/env bash
# Run a command against a Docker engine of its own:
#
#   scripts/with-docker.sh CMD [ARGS...]
#
# Starts Debian's dockerd (apt-get install docker.io) with its own data root, socket, pid file and
# exec root in a new directory under $TMPDIR (default /var/tmp), waits until it answers, runs CMD
# with DOCKER_HOST naming its socket, and however this script ends stops the containers left
# running, stops dockerd by its pid (it stops its own containerd), unmounts what is still mounted
# under the directory and deletes it; the exit status is CMD's. So nothing is shared with a
# system Docker, and every run starts from an empty image cache (as CI does).
#
# JPAL_DOCKER_TMPFS=SIZE (e.g. 6g) puts the directory on a tmpfs of at most SIZE, and CMD's
# TMPDIR in it: no disk writes while images are built, and deleting the images afterwards is
# instant (unmounting). It takes as much memory as it holds: make test-image's images and build
# cache came to 1.7 GB.
#
# JPAL_DOCKER_ROOT=DIR keeps the engine's data (images, build cache) in DIR instead, for
# quicker rebuilds by hand; DIR is not deleted. Storage: overlay2 (vfs where overlay2 does not
# mount, e.g. on an overlay root: JPAL_DOCKER_STORAGE=vfs). cgroupfs, since there is no systemd.
# No default bridge and no iptables rules: the host's network is left as it is, and containers
# use the host's (`--network host`), the only one from which the package registry is reached.
# Needs root.
set -euo pipefail

if [ $# -eq 0 ]; then
  echo "usage: $0 CMD [ARGS...]" >&2
  exit 2
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "$0: dockerd needs root" >&2
  exit 1
fi
DOCKERD=${DOCKERD:-/usr/sbin/dockerd}
if [ ! -x "$DOCKERD" ]; then
  echo "$0: $DOCKERD is missing: apt-get install docker.io" >&2
  exit 1
fi

run_dir=$(mktemp -d "${TMPDIR:-/var/tmp}/jpal-docker.XXXXXX")
data_root=${JPAL_DOCKER_ROOT:-$run_dir/data}
socket="$run_dir/docker.sock"
export DOCKER_HOST="unix://$socket"
# Debian's client, which speaks the API of Debian's dockerd (another client may be first on PATH)
DOCKER=${DOCKER:-/usr/bin/docker}
dockerd_pid=""

stop_engine() {
  if [ -n "$dockerd_pid" ] && kill -0 "$dockerd_pid" 2>/dev/null; then
    { "$DOCKER" ps -q 2>/dev/null || true; } | xargs -r "$DOCKER" rm -f >/dev/null 2>&1 || true
    kill -TERM "$dockerd_pid" 2>/dev/null || true
    for _ in $(seq 1 60); do
      kill -0 "$dockerd_pid" 2>/dev/null || break
      sleep 0.5
    done
    kill -KILL "$dockerd_pid" 2>/dev/null || true
    wait "$dockerd_pid" 2>/dev/null || true
  fi
  if mountpoint -q "$run_dir"; then
    echo "with-docker: the tmpfs held $(df -h --output=used "$run_dir" | tail -1 | tr -d ' ') at the end" >&2
  fi
  unmount_under "$run_dir/"
  [ -z "${JPAL_DOCKER_ROOT:-}" ] || unmount_under "$JPAL_DOCKER_ROOT/"
  ! mountpoint -q "$run_dir" || umount "$run_dir" || umount -l "$run_dir"
  rm -rf "$run_dir"
}

unmount_under() {  # what a killed engine may leave mounted (overlay layers, shm, netns), deepest first
  local target
  for target in $(findmnt -rn -o TARGET | grep -F "$1" | sort -r || true); do
    umount -l "$target" 2>/dev/null || true
  done
}
trap stop_engine EXIT
trap 'exit 130' INT
trap 'exit 143' TERM HUP

if [ -n "${JPAL_DOCKER_TMPFS:-}" ]; then
  mount -t tmpfs -o "size=$JPAL_DOCKER_TMPFS,mode=0711" jpal-docker "$run_dir"
  mkdir -p "$run_dir/tmp"
  export TMPDIR="$run_dir/tmp"
fi
mkdir -p "$data_root"
"$DOCKERD" \
  --data-root "$data_root" \
  --exec-root "$run_dir/exec" \
  --pidfile "$run_dir/dockerd.pid" \
  --host "$DOCKER_HOST" \
  --storage-driver "${JPAL_DOCKER_STORAGE:-overlay2}" \
  --exec-opt native.cgroupdriver=cgroupfs \
  --bridge none --iptables=false \
  --containerd-namespace jpal-test --containerd-plugins-namespace jpal-test-plugins \
  >"$run_dir/dockerd.log" 2>&1 &
dockerd_pid=$!

for _ in $(seq 1 120); do
  if ! kill -0 "$dockerd_pid" 2>/dev/null; then
    echo "$0: dockerd exited:" >&2
    tail -n 30 "$run_dir/dockerd.log" >&2
    exit 1
  fi
  "$DOCKER" version >/dev/null 2>&1 && break
  sleep 0.5
done
if ! "$DOCKER" version >/dev/null 2>&1; then
  echo "$0: dockerd did not answer within 60 s:" >&2
  tail -n 30 "$run_dir/dockerd.log" >&2
  exit 1
fi
echo "with-docker: DOCKER_HOST=$DOCKER_HOST (dockerd pid $dockerd_pid, log $run_dir/dockerd.log)" >&2
export DOCKER JPAL_DOCKERD_LOG="$run_dir/dockerd.log"
"$@"
