# Slim image of JPAL-HA Lab: `jpal serve` (which first migrates the database) on port 8000.
#   SQLite:     docker build -t jpal-ha-lab . && docker run -p 8000:8000 -v jpal-data:/data jpal-ha-lab
#   PostgreSQL: docker compose up --build (compose.yaml), or -e JPAL_DATABASE_URL=postgresql+psycopg://...
# Needs BuildKit (Docker 23 and later build with it; DOCKER_BUILDKIT=1 on Docker 20.10). No
# `# syntax=` line: the engine's own Dockerfile frontend, so nothing is pulled for it.
# psycopg's binary wheel brings its own libpq, so the image needs no system packages.
#
# BASE: any image with Python 3.11-3.13 and its venv module. Where no registry is reachable, a
# debootstrap of Debian bookworm imported with `docker import` (scripts/build-image.sh does it).
# requirements.lock (make lock) pins torch's CPU-only build, 2.13.0+cpu, which PyPI does not serve:
# pass an index that does (--build-arg PIP_EXTRA_INDEX_URL=...) or a folder of wheels that holds it,
# reachable from the build (--build-arg PIP_FIND_LINKS=http://HOST/wheels/). A CA bundle for a
# TLS-intercepting proxy goes in as a secret (--secret id=ca,src=/etc/ssl/certs/ca-certificates.crt),
# so it is not left in the image. These are build arguments only: none of them stays in the image.
ARG BASE=python:3.11-slim
FROM ${BASE}
ARG PIP_INDEX_URL
ARG PIP_EXTRA_INDEX_URL
ARG PIP_FIND_LINKS
WORKDIR /srv/jpal
COPY requirements.lock pyproject.toml README.md ./
COPY app ./app
COPY migrations ./migrations
COPY templates ./templates
COPY static ./static
COPY locales ./locales
# One layer: a venv (so that a base whose system Python refuses pip installs, PEP 668, Debian's,
# works too) with the pinned, hashed dependencies of requirements.lock (a package the lock lacks
# fails the build: --require-hashes), then the app itself built with the lock's setuptools and not
# resolved again (templates, static files, catalogues and migrations are package data), `pip check` (the lock
# is complete for this pyproject.toml); then what serving never reads goes: the packages' own test
# suites, torch's C++ headers, pip itself and the sources (and there is no pip cache).
RUN --mount=type=secret,id=ca \
    if [ -s /run/secrets/ca ]; then export PIP_CERT=/run/secrets/ca; fi \
    && export PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_ROOT_USER_ACTION=ignore \
    && python3 -m venv /opt/jpal \
    && /opt/jpal/bin/pip install --quiet --require-hashes -r requirements.lock \
    && /opt/jpal/bin/pip install --quiet --no-deps --no-build-isolation . \
    && /opt/jpal/bin/pip check \
    && /opt/jpal/bin/pip uninstall --quiet --yes pip \
    && site=$(/opt/jpal/bin/python3 -c 'import sysconfig; print(sysconfig.get_path("purelib"))') \
    && find "$site" -type d -name tests -prune -exec rm -rf {} + \
    && rm -rf "$site/torch/include" \
    && cd / && rm -rf /srv/jpal /root/.cache \
    && useradd --create-home --uid 10001 jpal && mkdir -p /data && chown jpal /data
# JPAL_COMPILED_CACHE: the compiled numerics' code (Numba's cache) on the volume, so a restarted
# container loads it instead of compiling again
ENV PATH=/opt/jpal/bin:$PATH PYTHONUNBUFFERED=1 JPAL_DATA_DIR=/data JPAL_COMPILED_CACHE=/data/compiled-cache
WORKDIR /data
USER 10001
# /data: the SQLite database (unless JPAL_DATABASE_URL names another) and the cookie-signing key
VOLUME /data
EXPOSE 8000
# JPAL_HEALTH_URL: where the check asks, for a container that serves on another port (host network)
HEALTHCHECK --interval=10s --timeout=5s --start-period=60s \
    CMD ["python3", "-c", "import os, urllib.request as u; u.urlopen(os.environ.get('JPAL_HEALTH_URL', 'http://127.0.0.1:8000/health'), timeout=4)"]
ENTRYPOINT ["jpal"]
CMD ["serve", "--host", "0.0.0.0", "--port", "8000"]
