# JPAL-HA Lab on PostgreSQL:  docker compose up --build   then open http://127.0.0.1:8000
# The app waits for the database's healthcheck, migrates it (`jpal serve` does) and serves.
# Set JPAL_DB_PASSWORD (URL-safe characters) and JPAL_BASE_URL (the public address printed in
# participant links) in the environment or in a .env file next to this one.
# Dashboard account: docker compose exec app jpal admin create-user NAME
services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: jpal
      POSTGRES_PASSWORD: ${JPAL_DB_PASSWORD:-jpal}
      POSTGRES_DB: jpal
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U jpal -d jpal"]
      interval: 5s
      timeout: 5s
      retries: 20
    restart: unless-stopped

  app:
    build:
      context: .
      args:
        PIP_EXTRA_INDEX_URL: ${PIP_EXTRA_INDEX_URL:-}
    # several server processes share the port; any of them serves any session (docs/deployment.md)
    command: ["serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "${JPAL_WORKERS:-2}"]
    stop_grace_period: 40s # jpal serve's 30 s for the answers in flight, before Docker's SIGKILL
    environment:
      JPAL_DATABASE_URL: postgresql+psycopg://jpal:${JPAL_DB_PASSWORD:-jpal}@db:5432/jpal
      JPAL_BASE_URL: ${JPAL_BASE_URL:-http://127.0.0.1:8000}
    depends_on:
      db:
        condition: service_healthy
    ports:
      - "${JPAL_PORT:-8000}:8000"
    volumes:
      - jpal-data:/data # the cookie-signing key, so that dashboard logins survive a restart
    restart: unless-stopped

volumes:
  pgdata:
  jpal-data:
