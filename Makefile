# Two commands do all the set-up on a fresh clone: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Every install takes the versions the tests ran with (constraints.txt, the lock file).
INSTALL := $(BIN)/python -m pip install --quiet --constraint constraints.txt
# The tests run in parallel (pytest-xdist), one worker per core unless WORKERS says otherwise.
WORKERS ?= auto

.PHONY: demo test test-fast test-golden-baseline lint bench install lock clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(INSTALL) -e ".[dev,ray,quantum,deep]"
	touch $(STAMP)

install: $(STAMP)

# The main job: the paper's Fig. 3 reproduction on the built-in presets (results/reproduce).
# --resume makes it idempotent: a finished folder only gets its tables and report rebuilt.
demo: $(STAMP)
	$(BIN)/uavqirl reproduce --resume

# Every test (CI runs this one), the ten slowest named at the end.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(WORKERS) --durations=10

# The tests not marked slow, for the edit-test loop.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n $(WORKERS) -m "not slow"

# The golden records again, with NumPy held to its baseline dispatch, where they must be
# reproduced bit for bit (CI runs this after `make test`; docs/design.md, "Determinism").
test-golden-baseline: $(STAMP)
	$(BIN)/python tests/golden/records.py --test -q -n $(WORKERS)

# The benchmarks the README's and docs' speed figures come from, into benchmarks/record.json
# (on an idle machine: minutes), and the README's speed table rewritten from it.
bench: $(STAMP)
	$(BIN)/python benchmarks/record.py --readme

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/mypy

# Resolve constraints.txt afresh: the newest versions the ranges allow, installed together in a
# throw-away environment with every extra and the packages later work pins (LOCK_ALSO).
# An upgrade of the lock is a commit of its own, after `make test` passed with it.
LOCK_ALSO := "optuna>=4,<6"
lock:
	rm -rf .lock-venv
	$(PYTHON) -m venv .lock-venv
	.lock-venv/bin/python -m pip install --quiet --upgrade pip
	.lock-venv/bin/python -m pip install --quiet -e ".[dev,ray,quantum,deep]" $(LOCK_ALSO)
	sed -n '/^#/p' constraints.txt > .lock-venv/constraints.txt
	.lock-venv/bin/python -m pip freeze --exclude-editable >> .lock-venv/constraints.txt
	mv .lock-venv/constraints.txt constraints.txt
	rm -rf .lock-venv

clean:
	rm -rf $(VENV) build dist src/*.egg-info
