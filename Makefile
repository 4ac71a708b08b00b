# Both targets set up everything they need on a fresh clone.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint typecheck pytest bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/tsitl demo --run-dir runs/demo

lint: $(STAMP)
	$(BIN)/ruff check emulator ground protocol tests bench
	$(BIN)/ruff format --check emulator ground protocol tests bench

typecheck: $(STAMP)
	$(BIN)/mypy --strict

pytest: $(STAMP)
	$(BIN)/python -m pytest -q -ra

test: lint typecheck pytest

bench: $(STAMP)
	$(BIN)/python bench/bench_fix.py
	$(BIN)/python bench/bench_flight.py --speedup 25,30

clean:
	rm -rf $(VENV) runs build *.egg-info
