# mrplan: every target works from a fresh clone; .venv/ is created on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SETUP ?= 4
FAULTS ?=
SEED ?= 1
TIME_LIMIT ?= 20
# SERVE=1: the broker keeps serving the plan (until Ctrl-C) on 127.0.0.1:$(PORT), where
# `mrplan result greenhouse-$(SETUP)` asks by default
SERVE ?=
PORT ?= 7447
# CONSOLE=1: the operator's console on http://127.0.0.1:8080/ (CONSOLE=PORT for another
# port), its URL printed; EXECUTE=1 carries the plan out at speed-up $(SPEEDUP)
CONSOLE ?=
EXECUTE ?=
SPEEDUP ?= 20
# workers for the unit tests (pytest-xdist): one per core
TEST_WORKERS ?= $(shell nproc 2>/dev/null || echo 2)

.PHONY: install test test-fast run-greenhouse bench paper lint typecheck clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev,exact,console]'
	@echo "compiling the schedule kernels into numba's cache (once per install: about 3 minutes on 2 cores, 2 of them the routing fast path's)"
	@$(BIN)/python -c "from agents.runtime import warm_all; print(f'schedule kernels ready in {warm_all():.0f} s')"
	touch $(STAMP)

install: $(STAMP)

# the unit tests on every core (pytest-xdist, a file per worker: module fixtures stay in one
# process), then the process-spawning tests one at a time (their processes use the cores);
# both parts run, and a failure in either fails the target
test: $(STAMP)
	@st=0; \
	$(BIN)/python -m pytest -q --durations=15 -n $(TEST_WORKERS) --dist loadfile tests/unit || st=1; \
	$(BIN)/python -m pytest -q --durations=30 tests/integration tests/console || st=1; \
	exit $$st

# the unit tests only (no robot process spawned), on every core
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile tests/unit

run-greenhouse: $(STAMP)
	$(BIN)/mrplan run greenhouse --setup $(SETUP) --seed $(SEED) --time-limit $(TIME_LIMIT) $(if $(FAULTS),--faults '$(FAULTS)',) $(if $(SERVE),--serve --listen tcp/127.0.0.1:$(PORT),) $(if $(EXECUTE),--execute --speedup $(SPEEDUP),) $(if $(CONSOLE),--console=$(if $(filter 1,$(CONSOLE)),8080,$(CONSOLE)),) --out out/greenhouse/setup-$(SETUP)/plan.json

bench: $(STAMP)
	$(BIN)/pip install --quiet -e '.[bench]' || echo "PyVRP not installed: cmdvrp_full runs mrplan alone"
	$(BIN)/python -m benchmarks.run $(if $(QUICK),--quick,) $(if $(LONG),--long,)

paper: $(STAMP)
	$(BIN)/python -m benchmarks.paper

lint: $(STAMP)
	$(BIN)/ruff check mrplan agents mission transport scenarios tests benchmarks
	$(BIN)/mypy

clean:
	rm -rf $(VENV) out .pytest_cache
