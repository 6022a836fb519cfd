# Two commands on a fresh machine: `make run` and `make test` (see README).
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: run test install install-dev lint typecheck unit bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

install: $(BIN)/python
	$(BIN)/pip install --quiet -e .

install-dev: $(BIN)/python
	$(BIN)/pip install --quiet -e '.[dev,ray]'

HOST ?= 127.0.0.1
PORT ?= 8000

# The main job: migrate the embedded SQLite database (data/jpal.sqlite3), create a demo session of
# each algorithm, print their links, and serve the app.
run: install
	$(BIN)/jpal serve --host $(HOST) --port $(PORT) --demo

lint:
	$(BIN)/ruff format --check app tests benchmarks
	$(BIN)/ruff check app tests benchmarks
	$(BIN)/bandit -q -c pyproject.toml -r app

typecheck:
	$(BIN)/mypy app

unit:
	$(BIN)/pytest -q

# Browser tests need Debian's chromium at /usr/bin/chromium (.ci/run installs it).
test: install-dev lint typecheck unit

bench: install
	$(BIN)/python benchmarks/simulate.py

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
