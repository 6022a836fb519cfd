# PostgreSQL from Debian's own packages, on the same debootstrap base as the app image
# (scripts/build-image.sh), for tests/e2e/test_image.py where no registry serves postgres:15.
# It takes the official image's POSTGRES_USER, POSTGRES_PASSWORD and POSTGRES_DB (compose.yaml's db
# service sets them) and PGPORT (with host networking, a free port of the test's).
# Built with --network host: only the host's network reaches Debian's mirror.
ARG BASE=jpal-base:bookworm
FROM ${BASE}
RUN apt-get update -qq \
    && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends postgresql-15 >/dev/null \
    && rm -rf /var/lib/apt/lists/* /var/cache/apt/* \
    && mkdir -p /var/lib/postgresql/data /run/postgresql \
    && chown postgres:postgres /var/lib/postgresql/data /run/postgresql
COPY entrypoint.sh /usr/local/bin/postgres-entrypoint
ENV PATH=/usr/lib/postgresql/15/bin:$PATH PGDATA=/var/lib/postgresql/data
USER postgres
ENTRYPOINT ["/usr/local/bin/postgres-entrypoint"]
