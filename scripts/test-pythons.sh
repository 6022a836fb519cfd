#!/usr/bin/env bash
# The core and service unit tests under each Python in $TEST_PYTHONS (default "3.12 3.13"), each
# in its own venv, next to the main suite's 3.11 (.venv). The venvs live outside the checkout
# ($JPAL_PYTHON_VENVS, default ~/.cache/jpal-lab/venv-3.X) so that every clone on a machine (CI's
# included) reuses their few GB of torch; the checkout itself is installed into them each time. The interpreter is
# pyenv's newest 3.X.Y, else python3.X on PATH; with neither, pyenv installs it if it is there.
#
# Ray's backend tests are left out (ray is an extra, and its tests start a cluster); everything
# else in tests/core and tests/services runs, each test on its own SQLite file. The test-only
# packages those need (pytest, hypothesis, frictionless, the parquet extra's pyarrow) are installed
# beside the checkout.
#
# torch==2.13.0 has no CPU-only wheel for 3.12/3.13 on PyPI (only this machine's local cp311 one),
# so pip installs PyPI's CUDA build there with its nvidia-* dependencies: about 3 GB and 9 minutes
# a version on a new machine, from the venv itself after that. `--dependencies` only makes the
# venvs and installs those third-party packages (not the checkout, whose editable install would
# rewrite its egg-info under a running `make test`): .ci/run starts it in the background beside
# `make test`, so that a new machine's downloads overlap the suite instead of following it.
set -euo pipefail
cd "$(dirname "$0")/.."
PYENV_ROOT="${PYENV_ROOT:-$HOME/.pyenv}"
status=0

interpreter() {  # the path of a Python $1 (e.g. 3.12), or nothing
  local found
  found=$(ls -d "$PYENV_ROOT"/versions/"$1".* 2>/dev/null | sort -V | tail -1 || true)
  if [ -n "$found" ] && [ -x "$found/bin/python" ]; then echo "$found/bin/python"; return; fi
  command -v "python$1" || true
}

prepare() {  # the venv of Python $1, made if missing, with the checkout installed into it
  local version=$1 python venv
  python=$(interpreter "$version")
  if [ -z "$python" ] && command -v pyenv >/dev/null; then
    pyenv install --skip-existing "$version"
    python=$(interpreter "$version")
  fi
  if [ -z "$python" ]; then
    echo "test-pythons: Python $version is missing: install it (pyenv install $version, or apt-get install python$version-venv)" >&2
    return 1
  fi
  venv=$(venv_of "$version")
  if [ ! -x "$venv/bin/python" ]; then
    mkdir -p "$(dirname "$venv")"
    "$python" -m venv "$venv"
  fi
  if [ "$only_dependencies" = 1 ]; then
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r <(project_dependencies "$venv") $TEST_ONLY
  else
    PYTHONWARNINGS="ignore:Editable installation" "$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
      -e ".[parquet]" $TEST_ONLY
  fi
}

TEST_ONLY='pytest>=9 hypothesis>=6.100 frictionless>=5.18'

project_dependencies() {  # pyproject's dependencies and its parquet extra, one a line
  "$1/bin/python" -c 'import tomllib; p = tomllib.load(open("pyproject.toml", "rb"))["project"]
print("\n".join(p["dependencies"] + p["optional-dependencies"]["parquet"]))'
}

venv_of() { echo "${JPAL_PYTHON_VENVS:-$HOME/.cache/jpal-lab}/venv-$1"; }

# The installs go one after the other (pip's cache and the checkout's egg-info are shared); the
# test runs go side by side, each one pytest process on one core, its output to its own log,
# printed in order when all are done.
only_dependencies=0
[ "${1:-}" = --dependencies ] && only_dependencies=1
versions=(${TEST_PYTHONS:-3.12 3.13})
for version in "${versions[@]}"; do
  prepare "$version" || exit 1
done
[ "$only_dependencies" = 1 ] && { echo "test-pythons: the dependencies of ${versions[*]} are installed"; exit 0; }
logs=$(mktemp -d)
trap 'rm -rf "$logs"' EXIT
pids=()
for version in "${versions[@]}"; do
  venv=$(venv_of "$version")
  {
    echo "== Python $("$venv/bin/python" -c 'import platform; print(platform.python_version())') ($venv)"
    "$venv/bin/python" -m pytest -q -p no:cacheprovider tests/core tests/services \
      --ignore tests/services/test_ray_backend.py
  } >"$logs/$version.log" 2>&1 &
  pids+=($!)
done
for k in "${!versions[@]}"; do
  wait "${pids[$k]}" || status=1
  cat "$logs/${versions[$k]}.log"
done
exit $status
