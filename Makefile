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
	$(BIN)/pip install --quiet -e '.[dev]'

# The main job. Until the web app exists: a short demo simulation of each algorithm.
run: install
	$(BIN)/jpal simulate --algorithm jpal-ha --trials 4 --workers 2 --seed 1
	$(BIN)/jpal simulate --algorithm jpal --trials 4 --workers 2 --seed 1
	$(BIN)/jpal simulate --algorithm parenting --trials 4 --workers 2 --seed 1

lint:
	$(BIN)/ruff format --check app tests benchmarks
	$(BIN)/ruff check app tests benchmarks

typecheck:
	$(BIN)/mypy app

unit:
	$(BIN)/pytest -q

test: install-dev lint typecheck unit

bench: install
	$(BIN)/python benchmarks/simulate.py

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
