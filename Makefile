# Two commands do all set-up: `make run` and `make test` (see README.md).
PY      ?= python3.11
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
export DAGSTER_HOME ?= $(CURDIR)/.dagster_home
export MPLBACKEND := Agg

.PHONY: env lock run lint test test-fast bench validate dev reproduce curves sim study clean postgres-server

env: $(STAMP)

# open3d's wheel links against libusb-1.0 (Debian package libusb-1.0-0); install it when missing.
$(STAMP): pyproject.toml constraints.txt
	@dpkg -s libusb-1.0-0 >/dev/null 2>&1 || { \
	  echo "installing libusb-1.0-0 (needed by open3d)"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null; }
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	# every package at the version of constraints.txt, the locked environment the tests passed on
	$(BIN)/python -m pip install -q -c constraints.txt pip
	# torch is pinned to the CPU build (a bare `torch` pulls a multi-GB CUDA build)
	$(BIN)/python -m pip install -q -c constraints.txt "torch==2.13.0"
	$(BIN)/python -m pip install -q -c constraints.txt -e ".[test]"
	@touch $(STAMP)

# refresh constraints.txt: resolve pyproject's floors afresh in a throwaway venv and freeze it
# (the local label of the CPU torch build is dropped, so PyPI's 2.13.0 satisfies the pin elsewhere)
LOCKENV := .lockenv
lock:
	rm -rf $(LOCKENV) && $(PY) -m venv $(LOCKENV)
	$(LOCKENV)/bin/python -m pip install -q --upgrade pip
	$(LOCKENV)/bin/python -m pip install -q "torch==2.13.0"
	$(LOCKENV)/bin/python -m pip install -q -e ".[test]"
	{ echo "# locked environment: make lock regenerates this file (pip freeze of a fresh resolve)"; \
	  $(LOCKENV)/bin/python -m pip freeze --all --exclude-editable | sed 's/+cpu$$//'; } > constraints.txt.tmp
	mv constraints.txt.tmp constraints.txt
	rm -rf $(LOCKENV)

# instance config (telemetry off, run monitoring on): assets/instance.py
$(DAGSTER_HOME)/dagster.yaml: assets/instance.py | $(STAMP)
	$(BIN)/python -m assets.instance $@

run: env $(DAGSTER_HOME)/dagster.yaml
	$(BIN)/python -m assets.run_all

# the full study: both tasks, five policies, three training seeds (docs/results.md estimates its time)
reproduce: env $(DAGSTER_HOME)/dagster.yaml
	$(BIN)/python -m assets.run_all --plan reproduce

# learning curves of A1, A2, TACIT and the oracle on ball (docs/results.md: the curves and their time)
curves: env $(DAGSTER_HOME)/dagster.yaml
	$(BIN)/python -m assets.run_all --plan curves

# the simulation benchmark: fruit, peg_grid, cube and handover, A1, A2 and TACIT at seed 1, Tables IV and V
# (docs/simulation.md estimates its time)
sim: env $(DAGSTER_HOME)/dagster.yaml
	$(BIN)/python -m assets.run_all --plan sim

# the paper's study, resumable: Tables IV and V (the cells of `make sim`) and Table VI's three-seed controls on ball
# and peg_grid, seed 1 of every cell first; a rollout whose summary is stored is skipped (docs/study.md).
# STUDY_FLAGS adds options, e.g. STUDY_FLAGS="--only table6-seed1 --tasks peg_grid --commit-results"; `--list`
# prints the plan and its time estimate
STUDY_FLAGS ?=
study: env $(DAGSTER_HOME)/dagster.yaml
	$(BIN)/python -m assets.run_all --plan study $(STUDY_FLAGS)

lint: env
	$(BIN)/ruff check .

# the PostgreSQL server binaries (initdb, pg_ctl) that tests/test_postgres_instance.py starts a
# throwaway server on 127.0.0.1 with (assets/local_postgres.py); installed when missing
postgres-server:
	@dpkg -s postgresql >/dev/null 2>&1 || { \
	  echo "installing postgresql (server binaries for the PostgreSQL instance test)"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq postgresql >/dev/null; }

# lint first: a tree that ruff rejects does not get tested
# the suite in TEST_WORKERS pytest-xdist processes, one test file per worker at a time (--dist loadfile keeps each
# file's module fixtures, the end-to-end runs, in one process); 2: this machine's cores. TEST_WORKERS=0: one process
TEST_WORKERS ?= 2
PYTEST := $(BIN)/python -m pytest -q -n $(TEST_WORKERS)
test: lint postgres-server
	$(PYTEST) --dist loadfile

# the same, without the tests marked slow (end-to-end runs, closed loops, training loops, simulated
# demonstrations, Dagster subprocesses and materialisations): about 85 s of CPU, under a minute on two free
# cores (docs/reproducibility.md). make test runs them all
test-fast: lint
	$(PYTEST) --dist loadfile -m "not slow"

bench: env
	$(BIN)/python -m benchmarks.run

dev: env $(DAGSTER_HOME)/dagster.yaml
	$(BIN)/dagster dev -w dagster_workspace.yaml

validate: env
	$(BIN)/dagster definitions validate -m assets.definitions

clean:
	rm -rf $(VENV) .dagster_home data reports
