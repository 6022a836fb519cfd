# Slim image of JPAL-HA Lab: `jpal serve` (which first migrates the database) on port 8000.
#   SQLite:     docker build -t jpal-ha-lab . && docker run -p 8000:8000 -v jpal-data:/data jpal-ha-lab
#   PostgreSQL: docker compose up --build (compose.yaml), or -e JPAL_DATABASE_URL=postgresql+psycopg://...
# psycopg's binary wheel brings its own libpq, so the image needs no system packages.
# PyPI's torch wheel for Linux is the large CUDA build; to get the CPU-only build, pass the index
# that serves it: docker build --build-arg PIP_EXTRA_INDEX_URL=<cpu wheel index> .
# BASE: any image with Python 3.11-3.13 and its venv module (e.g. a debootstrap of Debian bookworm
# imported with `docker import`, where no registry is reachable).
ARG BASE=python:3.11-slim
FROM ${BASE}
ARG PIP_EXTRA_INDEX_URL=""
ENV PIP_EXTRA_INDEX_URL=${PIP_EXTRA_INDEX_URL} PIP_NO_CACHE_DIR=1 PYTHONUNBUFFERED=1 JPAL_DATA_DIR=/data
WORKDIR /srv/jpal
COPY pyproject.toml README.md ./
COPY app ./app
COPY migrations ./migrations
COPY templates ./templates
COPY static ./static
# a regular (not editable) install: templates, static files and migrations are package data
RUN pip install . && useradd --create-home jpal && mkdir -p /data && chown jpal /data
USER jpal
# /data: the SQLite database (unless JPAL_DATABASE_URL names another) and the cookie-signing key
VOLUME /data
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=5s --start-period=60s \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=4)"]
ENTRYPOINT ["jpal"]
CMD ["serve", "--host", "0.0.0.0", "--port", "8000"]
