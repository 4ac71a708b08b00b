# Both targets set up everything they need on a fresh clone.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
EXTRAS := $(VENV)/.installed-extras

.PHONY: demo test test-unit test-fast test-slow test-compose wheelhouse base-image test-latest test-oldest lock verify tools lint typecheck pytest bench bench-navigation bench-gcs bench-campaign bench-flight bench-formation bench-view bench-cooperative clean

# exact versions from the lock files (made by `make lock`); pyproject keeps the lower
# bounds, and test-latest / test-oldest run on the newest and the lowest.
# requirements.lock: what `make demo` needs, nothing more (the core);
# requirements-extras.lock: every extra (tests, view, smoother, campaigns, GCSs) on top,
# without MAVProxy's map and image modules (vtk, opencv: 850 MB that no test uses).
# --no-compile, then compileall of all but what nothing here imports (the packages' own
# tests, pymavlink's other dialects: 85 MB of bytecode): a process must not compile at
# every start where PYTHONDONTWRITEBYTECODE is set
PYC_SKIP := /tests?/|/pymavlink/dialects/v10/(?!ardupilotmega)|/pymavlink/dialects/v20/(?!ardupilotmega|common|minimal|standard|telemetric)
COMPILE = $(BIN)/python -m compileall -q -j 0 -x '$(PYC_SKIP)' \
	"$$($(BIN)/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" >/dev/null
$(STAMP): pyproject.toml requirements.lock Makefile protocol/telemetric.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet --no-compile -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps -e .
	$(BIN)/tsitl dialect --install >/dev/null   # pymavlink's tools decode the dialect by name
	$(COMPILE)
	touch $(STAMP)

$(EXTRAS): $(STAMP) requirements-extras.lock
	$(BIN)/python -m pip install --quiet --no-deps --no-compile -r requirements-extras.lock
	$(COMPILE)
	touch $(EXTRAS)

# the demo flies in lockstep (no slot can be lost); `make demo PACE=25` paces it at 25x
PACE ?=
demo: $(STAMP)
	$(BIN)/tsitl demo $(if $(PACE),--speedup $(PACE))

# every shipped scenario in memory against emulator/scenarios/digests.toml
verify: $(STAMP)
	$(BIN)/tsitl verify

# the lock files from pyproject's bounds: the newest versions that satisfy them today
LOCK_FLAGS := -q --strip-extras --no-emit-index-url --no-emit-trusted-host --no-emit-find-links
lock: $(EXTRAS)
	$(BIN)/python -m pip install --quiet pip-tools
	$(BIN)/pip-compile $(LOCK_FLAGS) -o requirements.lock pyproject.toml
	$(BIN)/pip-compile $(LOCK_FLAGS) -c requirements.lock \
	  --extra test --extra view --extra coop --extra campaign --extra gcs \
	  --unsafe-package vtk --unsafe-package opencv-python \
	  --unsafe-package quantized-mesh-tile --unsafe-package shapely \
	  -o requirements-extras.lock pyproject.toml

lint: $(EXTRAS)
	$(BIN)/ruff check emulator ground protocol tests bench docs/examples
	$(BIN)/ruff format --check emulator ground protocol tests bench docs/examples

typecheck: $(EXTRAS)
	$(BIN)/mypy --strict

# what the tests need from the system: Debian's docker-compose validates the compose file,
# Debian's Chromium is the browser of the live view's test
tools:
	@missing=""; \
	command -v docker-compose >/dev/null 2>&1 || missing="$$missing docker-compose"; \
	command -v chromium >/dev/null 2>&1 || missing="$$missing chromium"; \
	$(if $(COMPOSE_TOOLS),command -v dockerd >/dev/null 2>&1 || missing="$$missing docker.io"; \
	command -v debootstrap >/dev/null 2>&1 || missing="$$missing debootstrap";) \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get update -q >/dev/null && apt-get install -y -q $$missing >/dev/null; \
	  else echo "note:$$missing missing; the tests that need them will be skipped"; fi; \
	fi

# pure modules, no processes, no sockets (target: under 15 s)
UNIT := tests/test_portable.py tests/test_codec.py tests/test_events.py tests/test_tdma.py \
	tests/test_timebase.py tests/test_ranging.py tests/test_status.py tests/test_ports.py \
	tests/test_units.py tests/test_solve.py tests/test_dop.py tests/test_solvers.py \
	tests/test_closed_form4.py tests/test_bounds.py tests/test_single.py tests/test_api.py \
	tests/test_measurements.py tests/test_plan_check.py tests/test_clock.py tests/test_channel.py \
	tests/test_layers.py tests/test_store.py tests/test_config.py tests/test_geometry.py
test-unit: $(EXTRAS)
	$(BIN)/python -m pytest -q -ra -n auto $(UNIT)

# the fast suite: everything in memory, on every core (target: under 60 s on 2 cores)
test-fast: $(EXTRAS) tools
	$(BIN)/python -m pytest -q -ra -m "not slow" -n auto --durations=30

# real processes and sockets, two tests at a time (each run is built to hold under load)
test-slow: $(EXTRAS) tools
	$(BIN)/python -m pytest -q -ra -m "slow and not compose" -n 2 --dist loadgroup --durations=30

# the image from a wheelhouse of the lock (no index inside the build)
WHEELHOUSE := build/wheelhouse
wheelhouse: $(STAMP)
	rm -rf $(WHEELHOUSE) && mkdir -p $(WHEELHOUSE)
	$(BIN)/python -m pip wheel --quiet -r requirements.lock -w $(WHEELHOUSE)
	$(BIN)/python -m pip wheel --quiet --no-deps -w $(WHEELHOUSE) .
	cp requirements.lock $(WHEELHOUSE)/

# a base image without a registry: Debian's minimal root with Python, by debootstrap from
# the mirror apt uses here (MIRROR=... to name another), made an image by docker import;
# kept in the engine between runs
BASE_IMAGE := tsitl-base:bookworm
MIRROR ?= $(shell (sed -n 's/^URIs: *//p' /etc/apt/sources.list.d/*.sources; \
	awk '$$1 == "deb" {print $$2}' /etc/apt/sources.list) 2>/dev/null | grep -v security | head -n 1)
base-image:
	@if docker image inspect $(BASE_IMAGE) >/dev/null 2>&1; then echo "$(BASE_IMAGE): cached"; else \
	  test -n "$(MIRROR)" || { echo "base-image: no Debian mirror in apt's sources: MIRROR=..."; exit 2; }; \
	  root=$$(mktemp -d) && \
	  debootstrap --variant=minbase --include=python3,python3-venv bookworm $$root "$(MIRROR)" >build/debootstrap.log 2>&1 && \
	  tar -C $$root -c . | docker import - $(BASE_IMAGE) >/dev/null && rm -rf $$root && \
	  echo "$(BASE_IMAGE): made by debootstrap"; fi

# the five UAVs and the ground as containers on a real engine (started here if none runs,
# stopped after if this started it); skipped only where no engine can start, and in CI
# (CI set) that fails instead
test-compose: $(EXTRAS)
	$(MAKE) tools COMPOSE_TOOLS=1
	@mkdir -p build; code=0; .ci/engine start || code=$$?; \
	if [ $$code = 3 ]; then \
	  if [ -n "$${CI:-}" ]; then echo "test-compose: no Docker engine can start here (CI)"; exit 1; fi; \
	  echo "test-compose: SKIPPED: no Docker engine can start on this machine"; exit 0; \
	elif [ $$code != 0 ]; then exit $$code; fi; \
	trap '.ci/engine stop' EXIT; \
	start=$$(date +%s); \
	$(MAKE) base-image wheelhouse && \
	TSITL_BASE=$(BASE_IMAGE) docker-compose build --quiet && \
	echo "image: $$(docker image inspect telemetric-sitl --format '{{.Size}}') bytes, made in $$(( $$(date +%s) - start )) s" && \
	$(BIN)/python -m pytest -q -ra -m compose --durations=5 tests/test_compose_engine.py

pytest: test-fast test-slow

test: lint typecheck pytest

# the fast suite and the reference digests on the newest versions pyproject allows
LATEST := .venv-latest
test-latest:
	test -x $(LATEST)/bin/python || $(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install --quiet --upgrade pip
	$(LATEST)/bin/python -m pip install --quiet --upgrade --upgrade-strategy eager -e '.[test,view,coop,campaign,gcs]'
	$(LATEST)/bin/tsitl --version
	$(LATEST)/bin/python -m pytest -q -ra -m "not slow" -n auto -p no:cacheprovider
	$(LATEST)/bin/tsitl verify --quick

# the reference digests on the lowest numpy and scipy pyproject allows
OLDEST := .venv-oldest
OLDEST_PINS := numpy==1.26.0 scipy==1.11.0
test-oldest:
	test -x $(OLDEST)/bin/python || $(PYTHON) -m venv $(OLDEST)
	$(OLDEST)/bin/python -m pip install --quiet --upgrade pip
	$(OLDEST)/bin/python -m pip install --quiet -e . $(OLDEST_PINS)
	$(OLDEST)/bin/tsitl --version
	$(OLDEST)/bin/tsitl verify --quick

bench: $(EXTRAS)
	$(BIN)/python bench/bench_fix.py
	$(BIN)/python bench/bench_flight.py --speedup 25,40,75 --lockstep --simulate
	$(BIN)/python bench/bench_navigation.py
	$(BIN)/python bench/bench_gcs.py
	$(BIN)/python bench/bench_campaign.py
	$(BIN)/python bench/bench_formation.py
	$(BIN)/python bench/bench_view.py
	$(BIN)/python bench/bench_view_browser.py
	$(BIN)/python bench/bench_cooperative.py

# cooperative positioning under GNSS jamming: every target of docs/COOPERATIVE.md (~20 min)
bench-cooperative: $(EXTRAS)
	$(BIN)/python bench/bench_cooperative.py

# the live view's update rate at speedup 1 and 25 and in lockstep, then how far the page
# lags the run in headless Chromium at speedup 1 (about 4 minutes)
bench-view: $(EXTRAS) tools
	$(BIN)/python bench/bench_view.py
	$(BIN)/python bench/bench_view_browser.py

# the whole paper flight paced at 25, 40 and 75, then in lockstep, alone and loaded
bench-flight: $(EXTRAS)
	$(BIN)/python bench/bench_flight.py --speedup 25,40,75 --lockstep --simulate

# formations of 4..50 members: the cost curve (one process per UAV) and the fix against N
bench-formation: $(EXTRAS)
	$(BIN)/python bench/bench_formation.py

# a campaign on one Dask worker and on every core: the speed-up (about a minute)
bench-campaign: $(EXTRAS)
	$(BIN)/python bench/bench_campaign.py

# MAVProxy on a 90 s run: parameter fetch times, link loss, replay of its tlog (~2 minutes)
bench-gcs: $(EXTRAS)
	$(BIN)/python bench/bench_gcs.py

# the navigation study alone (about 10 minutes on 2 cores): docs/NAVIGATION.md
bench-navigation: $(EXTRAS)
	$(BIN)/python bench/bench_navigation.py --out runs/navigation

clean:
	rm -rf $(VENV) $(LATEST) $(OLDEST) runs build *.egg-info
