# flexsat: the two commands of the README.
#   make run    -> core install in .venv (if missing), warm the kernel cache, reproduce the paper into out/reproduce
#   make test   -> .venv with the test extras (pytest, hypothesis, DAQP/quadprog/OSQP, dask, Basilisk), whole suite
#   make setup  -> core install + `flexsat warmup` (compiles every numba kernel once into the cache)
#   make bench  -> .venv with the bench extras (the reference QP solvers), the benchmark suite
# Each install level has its own stamp, so `make run` then `make test` adds the test extras to the same venv,
# and an edit of pyproject.toml reinstalls every level on its next use.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
CORE := $(VENV)/.flexsat-core
TEST := $(VENV)/.flexsat-test
BENCH := $(VENV)/.flexsat-bench
# pytest-xdist workers of `make test` (the suite is about 12 min of CPU: 6 min on 2 cores with 2 workers)
TEST_WORKERS ?= 2

.PHONY: run test bench setup clean

$(CORE): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(TEST): pyproject.toml $(CORE)
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $@

$(BENCH): pyproject.toml $(CORE)
	$(BIN)/python -m pip install --quiet -e ".[bench]"
	touch $@

setup: $(CORE)
	$(BIN)/flexsat warmup

run: setup
	$(BIN)/flexsat reproduce --out out/reproduce

test: $(TEST)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS)

bench: $(BENCH)
	$(BIN)/python -m benchmarks.run --out out/bench

clean:
	rm -rf out .pytest_cache
