# uvbrdf: two commands on a fresh machine (Python >= 3.11): `make demo` and `make test`.
# Each creates .venv from pyproject.toml when it is missing (fast when present), then runs.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.uvbrdf-installed

# Headless rendering (pyvista/VTK through EGL + Mesa) and a non-interactive matplotlib.
export PYVISTA_OFF_SCREEN := true
export VTK_DEFAULT_OPENGL_WINDOW := vtkEGLRenderWindow
export MPLBACKEND := Agg
# The batched solvers do many small products: one BLAS thread is faster on a 2-core machine.
export OPENBLAS_NUM_THREADS ?= 1
# One documented cache directory for tabulated libraries (see README, "Data").
export UVBRDF_CACHE_DIR ?= $(CURDIR)/.cache/uvbrdf
# Tests and CI read the reference data in ../shared when it is there (never required).
SHARED := $(abspath $(CURDIR)/../shared)
# The chapters' committed outputs were made with that data, so nbval compares them (strict
# --nbval) only when it is there; without it the chapters run on their synthetic stand-ins and
# nbval checks errors and the assert cells (--nbval-lax).
ifneq ($(wildcard $(SHARED)/README.md),)
export UVBRDF_SHARED_DIR ?= $(SHARED)
TEST_ENV := UVBRDF_DATA_DIR=$(SHARED)
NBVAL := --nbval
else
NBVAL := --nbval-lax
endif

.PHONY: venv demo test lint notebooks benchmarks clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[notebooks,test]'
	$(BIN)/python tools/compile_kernels.py
	@touch $(STAMP)

venv: $(STAMP)

# `uvbrdf run` on the simulated capture (cached under $(UVBRDF_CACHE_DIR)); its last line is the
# report's path (results/report.html); results/report.json holds the accuracy against the truth.
demo: $(STAMP)
	$(BIN)/uvbrdf demo --out results --force

# Two workers (pytest-xdist) on the two cores: a file's tests (a notebook's cells) stay on one
# worker, the benchmark smoke runs are spread (tests/conftest.py); WORKERS=0 runs in one process.
WORKERS ?= 2
test: $(STAMP)
	$(TEST_ENV) $(BIN)/python -m pytest -q --durations=15 -n $(WORKERS) --dist loadgroup \
		--doctest-modules uvbrdf tests \
		$(NBVAL) --nbval-current-env --nbval-cell-timeout=900 \
		--nbval-sanitize-with tests/nbval_sanitize.cfg notebooks/*.ipynb

lint: $(STAMP)
	$(BIN)/ruff check uvbrdf tests tools benchmarks notebooks
	$(BIN)/python -m mypy

notebooks: $(STAMP)
	$(TEST_ENV) $(BIN)/python tools/build_notebooks.py

benchmarks: $(STAMP)
	$(BIN)/python benchmarks/run_all.py $(if $(QUICK),--quick)

clean:
	rm -rf $(VENV) .cache results
