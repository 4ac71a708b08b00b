# Both targets set up everything they need on a fresh clone.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast test-slow tools lint typecheck pytest bench bench-navigation bench-gcs bench-campaign bench-flight bench-formation clean

$(STAMP): pyproject.toml Makefile protocol/telemetric.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	$(BIN)/tsitl dialect --install >/dev/null   # pymavlink's tools decode the dialect by name
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/tsitl demo

lint: $(STAMP)
	$(BIN)/ruff check emulator ground protocol tests bench docs/examples
	$(BIN)/ruff format --check emulator ground protocol tests bench docs/examples

typecheck: $(STAMP)
	$(BIN)/mypy --strict

# what the tests need from the system: Debian's docker-compose validates the compose file
tools:
	@command -v docker-compose >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get update -q >/dev/null && apt-get install -y -q docker-compose >/dev/null; \
	  else echo "note: docker-compose missing; its test will be skipped"; fi; }

# the fast suite: everything in memory (target: under 60 s on 2 cores)
test-fast: $(STAMP) tools
	$(BIN)/python -m pytest -q -ra -m "not slow"

# real processes and sockets
test-slow: $(STAMP) tools
	$(BIN)/python -m pytest -q -ra -m slow

pytest: test-fast test-slow

test: lint typecheck pytest

bench: $(STAMP)
	$(BIN)/python bench/bench_fix.py
	$(BIN)/python bench/bench_flight.py --speedup 25,40,75 --lockstep
	$(BIN)/python bench/bench_navigation.py
	$(BIN)/python bench/bench_gcs.py
	$(BIN)/python bench/bench_campaign.py
	$(BIN)/python bench/bench_formation.py

# the whole paper flight paced at 25, 40 and 75, then in lockstep, alone and loaded
bench-flight: $(STAMP)
	$(BIN)/python bench/bench_flight.py --speedup 25,40,75 --lockstep

# formations of 4..50 members: the cost curve (one process per UAV) and the fix against N
bench-formation: $(STAMP)
	$(BIN)/python bench/bench_formation.py

# a campaign on one Dask worker and on every core: the speed-up (about a minute)
bench-campaign: $(STAMP)
	$(BIN)/python bench/bench_campaign.py

# MAVProxy on a 90 s run: parameter fetch times, link loss, replay of its tlog (~2 minutes)
bench-gcs: $(STAMP)
	$(BIN)/python bench/bench_gcs.py

# the navigation study alone (about 10 minutes on 2 cores): docs/NAVIGATION.md
bench-navigation: $(STAMP)
	$(BIN)/python bench/bench_navigation.py --out runs/navigation

clean:
	rm -rf $(VENV) runs build *.egg-info
