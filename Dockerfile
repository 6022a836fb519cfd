# Slim image of JPAL-HA Lab: `jpal serve` (which first migrates the database) on port 8000.
#   SQLite:     docker build -t jpal-ha-lab . && docker run -p 8000:8000 -v jpal-data:/data jpal-ha-lab
#   PostgreSQL: docker compose up --build (compose.yaml), or -e JPAL_DATABASE_URL=postgresql+psycopg://...
# psycopg's binary wheel brings its own libpq, so the image needs no system packages.
# requirements.lock (make lock) pins torch's CPU-only build, 2.13.0+cpu, which PyPI does not serve:
# pass the index that does (--build-arg PIP_EXTRA_INDEX_URL=<cpu wheel index>), or a folder of
# wheels that holds it, reachable from the build (--build-arg PIP_FIND_LINKS=http://HOST/wheels/).
# BASE: any image with Python 3.11-3.13 and its venv module (e.g. a debootstrap of Debian bookworm
# imported with `docker import`, where no registry is reachable).
ARG BASE=python:3.11-slim
FROM ${BASE}
ARG PIP_EXTRA_INDEX_URL=""
ARG PIP_FIND_LINKS=""
ENV PIP_EXTRA_INDEX_URL=${PIP_EXTRA_INDEX_URL} PIP_FIND_LINKS=${PIP_FIND_LINKS} PIP_NO_CACHE_DIR=1 PYTHONUNBUFFERED=1 JPAL_DATA_DIR=/data
WORKDIR /srv/jpal
COPY requirements.lock pyproject.toml README.md ./
COPY app ./app
COPY migrations ./migrations
COPY templates ./templates
COPY static ./static
COPY locales ./locales
# The pinned, hashed dependencies of requirements.lock (make lock), then the app itself without
# resolving again; a regular install: templates, static files, catalogues and migrations are package data.
# A venv, so that a base whose system Python refuses pip installs (PEP 668, Debian's) works too.
RUN python3 -m venv /opt/jpal \
    && /opt/jpal/bin/pip install --require-hashes -r requirements.lock \
    && /opt/jpal/bin/pip install --no-deps . \
    && useradd --create-home --uid 10001 jpal && mkdir -p /data && chown jpal /data
ENV PATH=/opt/jpal/bin:$PATH
USER 10001
# /data: the SQLite database (unless JPAL_DATABASE_URL names another) and the cookie-signing key
VOLUME /data
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=5s --start-period=60s \
    CMD ["python3", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=4)"]
ENTRYPOINT ["jpal"]
CMD ["serve", "--host", "0.0.0.0", "--port", "8000"]
