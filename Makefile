# Two commands on a fresh machine: `make run` and `make test` (see README). Before each commit:
# `make check`, the fast lane (docs/testing.md).
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: run check fast-tests test bytecode test-postgres test-pythons test-image system-deps lock install install-dev lint typecheck unit unit-postgres bench messages clean

# Quiet installs (the first screen of `make run` is the demo links): pip's errors still show, its
# version nag and setuptools' notice about editable installs do not.
PIP := PYTHONWARNINGS="ignore:Editable installation" $(BIN)/pip --quiet --disable-pip-version-check

$(BIN)/python:
	@echo "Creating $(VENV) with $(PYTHON) and installing JPAL-HA Lab (the first time takes a few minutes)"
	@$(PYTHON) -m venv $(VENV)
	@$(PIP) install --upgrade pip

# The server's dependencies at the versions of requirements.lock, checked against its hashes (as the
# Dockerfile installs them), then the app itself without resolving again. The lock is made on
# Python 3.11 (its torch hash is the cp311 wheel's): another Python gets the same versions from the
# lock without the hashes (pip constraints), as close as that Python allows.
install: $(BIN)/python
	@if $(BIN)/python -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then \
		$(PIP) install --require-hashes -r requirements.lock; \
	else \
		sed -e '/^ *--hash/d' -e '/^ *#/d' -e 's/ *\\$$//' requirements.lock | grep '==' > $(VENV)/locked-versions.txt && \
		$(PIP) install -c $(VENV)/locked-versions.txt -r $(VENV)/locked-versions.txt; \
	fi
	@$(PIP) install --no-deps --no-build-isolation -e .
	@$(BIN)/pip check >/dev/null || $(BIN)/pip check

install-dev: $(BIN)/python
	@$(PIP) install -e '.[dev,ray]'

HOST ?= 127.0.0.1
PORT ?= 8000

# The main job: migrate the embedded SQLite database (data/jpal.sqlite3), create a demo session of
# each algorithm, print their links, and serve the app; its last lines name the front page.
# JPAL_DATA_DIR is made absolute (this checkout's data/), so the server never depends on the folder
# it is started from; one set in the environment wins.
run: install
	JPAL_DATA_DIR="$${JPAL_DATA_DIR:-$(CURDIR)/data}" $(BIN)/jpal serve --host $(HOST) --port $(PORT) --demo

# The fast lane, a few minutes: format, lint, types, and every test that starts no server, browser
# or other process and needs no PostgreSQL (the markers are applied in tests/conftest.py), on
# every core (pytest-xdist; a test module stays on one worker, so its module fixtures run once).
FAST_TESTS := not (e2e or browser or crash or postgres or subprocess)
check: lint typecheck fast-tests

fast-tests:
	$(BIN)/pytest -q -p no:cacheprovider -n auto --dist loadfile --durations=15 -m "$(FAST_TESTS)"

lint:
	$(BIN)/ruff format --check app tests benchmarks
	$(BIN)/ruff check app tests benchmarks
	$(BIN)/bandit -q -c pyproject.toml -r app

typecheck:
	$(BIN)/mypy app

# The whole suite, each test on its own SQLite file.
unit:
	$(BIN)/pytest -q --durations=25

# The tests that touch a database (pytest -m database: unit, API, CLI, crash and browser tests)
# again, each on its own database in a throwaway PostgreSQL cluster (scripts/with-postgres.sh;
# needs PostgreSQL's server binaries: apt-get install postgresql). The crash test kills the
# server 25 times here instead of 50, so that both passes fit CI's time budget.
unit-postgres:
	JPAL_CRASH_KILLS=25 scripts/with-postgres.sh $(BIN)/pytest -q -p no:cacheprovider --durations=25 -m database

# Browser tests need Debian's chromium at /usr/bin/chromium, the second pass PostgreSQL's server
# binaries: system-deps installs them when run as root, else says what to install and stops.
# The two passes run side by side (scripts/test-passes.sh): each keeps about one core busy.
test: system-deps install-dev lint typecheck bytecode
	@MAKE="$(MAKE)" scripts/test-passes.sh

# The app's bytecode, written once before the tests. These machines set PYTHONDONTWRITEBYTECODE=1,
# so no import writes a .pyc, and every `jpal` process the tests start (hundreds: servers, the
# crash test's restarts, CLI calls) compiled the app's ~150 modules from source again, about
# 0.5 s of each start. Python reads a .pyc whatever that variable says, and ignores a stale one.
bytecode:
	$(BIN)/python -m compileall -q app migrations

system-deps:
	@PYTHON=$(PYTHON) scripts/system-deps.sh

test-postgres: install-dev unit-postgres

# The core and service unit tests again under Python 3.12 and 3.13 (pyenv's), a venv each
# (~/.cache/jpal-lab/venv-3.12, ...; JPAL_PYTHON_VENVS moves them); TEST_PYTHONS="3.13" picks others. .ci/run calls it after make test.
test-pythons:
	scripts/test-pythons.sh

# The Docker image built for real and served from (scripts/test-image.sh): as root, installs
# Debian's docker.io and debootstrap, starts an engine of its own, builds a Debian base and the
# image on it from scratch, runs tests/e2e/test_image.py, stops the engine. .ci/run runs its script
# inside make test (AFTER_POSTGRES_PASS, scripts/test-passes.sh).
test-image: install-dev
	scripts/test-image.sh

# The server deployment's pinned dependencies with their hashes (what the Dockerfile installs); the
# loose ranges stay in pyproject.toml for library use. Made with pip-tools on Python 3.11; with the
# compiled extra (Numba), so that the image can run --numerics compiled.
lock: install-dev
	$(BIN)/pip install --quiet "pip-tools>=7.6"
	$(BIN)/pip-compile --quiet --extra compiled --strip-extras --generate-hashes --allow-unsafe --no-emit-index-url \
		--no-emit-find-links --output-file requirements.lock pyproject.toml

# The participant pages' message catalogues (docs/translating.md): extract every _() of the
# templates, t() of static/*.js and N_() of app/ (babel.cfg) into a temporary template, then update
# each language's locales/LANG/LC_MESSAGES/messages.po from it (a new message gets an empty
# translation, a changed one Babel's guess marked fuzzy; a removed one is kept as obsolete, #~).
# NEW_LANGUAGE=fr starts a catalogue for another language first.
BABEL_KEYWORDS := --no-default-keywords -k _ -k t -k N_
messages: $(BIN)/python
	@template=$$(mktemp --suffix=.pot) && \
	$(BIN)/pybabel -q extract -F babel.cfg $(BABEL_KEYWORDS) --add-location=file --sort-by-file \
		--project="JPAL-HA Lab" --copyright-holder="JPAL-HA Lab contributors" -o $$template . && \
	if [ -n "$(NEW_LANGUAGE)" ] && [ ! -f locales/$(NEW_LANGUAGE)/LC_MESSAGES/messages.po ]; then \
		$(BIN)/pybabel -q init -i $$template -d locales -l $(NEW_LANGUAGE); fi && \
	$(BIN)/pybabel -q update -i $$template -d locales --ignore-pot-creation-date; \
	status=$$?; rm -f $$template; exit $$status
	@echo "Updated locales/*/LC_MESSAGES/messages.po: fill in the empty and fuzzy translations, then run" \
		"$(BIN)/pytest -q tests/web/test_message_catalogue.py"

bench: install
	$(BIN)/python benchmarks/simulate.py

clean:
	rm -rf $(VENV) .venv-3.* build .pytest_cache .mypy_cache .ruff_cache
