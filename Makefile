# Two commands do all the set-up on a fresh clone: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast lint install clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev,ray,quantum]"
	touch $(STAMP)

install: $(STAMP)

# The main job: the paper's Fig. 3 reproduction on the built-in presets (results/reproduce).
# --resume makes it idempotent: a finished folder only gets its tables and report rebuilt.
demo: $(STAMP)
	$(BIN)/uavqirl reproduce --resume

# Every test (CI runs this one).
test: $(STAMP)
	$(BIN)/python -m pytest -q

# The tests not marked slow: about a minute, for the edit-test loop.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy

clean:
	rm -rf $(VENV) build dist src/*.egg-info
