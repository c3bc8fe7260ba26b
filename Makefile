# Two entry points for a fresh machine: `make demo` and `make test` (see README.md).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test test-fast lint bench

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/mcatune demo

# pytest exits 5 when it collects no test (with -n too); make treats any non-zero exit as
# failure. Two pytest-xdist workers, whole files each (--dist loadfile: a module's fixtures,
# its FMU builds and tunings, run once); many tests wait on timeouts, hangs and subprocesses,
# so the two overlap on 2 cores (README "Tests").
test: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2 --dist loadfile

# The tests not marked slow (each under a second when measured): under a minute, for the
# edit-test loop. `make test` is the one that counts.
test-fast: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2 --dist loadfile -m "not slow"

lint: $(STAMP)
	$(BIN)/ruff check mcatune tests benchmarks traces experiments

bench: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python benchmarks/evaluation.py
