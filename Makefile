# perifem: `make demo` and `make test` each set themselves up (tools/setup.sh, idempotent).
SHELL := /bin/bash
VENV  := .venv
PY    := $(VENV)/bin/python
NP    ?= 2
# Open MPI refuses root without these; 2 cores need oversubscription for any extra rank.
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
export OMPI_MCA_rmaps_base_oversubscribe := 1
export OMP_NUM_THREADS := 1
export OPENBLAS_NUM_THREADS := 1
MPIRUN := mpirun --allow-run-as-root --oversubscribe -n $(NP)
PYTEST := -m pytest -p no:cacheprovider --color=no
# PERIDEM=path/to/PeriDEM (its executable or build folder): the PeriDEM comparisons run PeriDEM too
# (tests: the PERIDEM environment variable); without it they use PeriDEM's recorded figures.
PERIDEM ?=
export PERIDEM
PERIDEM_ARG := $(if $(PERIDEM),--peridem $(PERIDEM))

.PHONY: setup demo test test-fast test-serial test-mpi docs docs-tables shapes-figure bench-pd bench-contact bench-accessibility \
	bench-accessibility-certified bench-accessibility-certified-3d bench-peridem bench-peridem-3d bench-paper-scene peridem-scenes

setup:
	@bash tools/setup.sh

# One process: the demo's 30 rigid grains are too few to gain from a second rank.
demo: setup
	$(VENV)/bin/perifem demo --out results/demo

# make test: everything (the docs build and its staleness check are tests/test_docs.py);
# make test-fast: the same without the tests marked slow.
test: setup
	$(PY) $(PYTEST) -q --with-mpi
	$(MPIRUN) $(PY) $(PYTEST) -q --with-mpi -m mpi

test-fast: setup
	$(PY) $(PYTEST) -q --with-mpi -m "not slow"
	$(MPIRUN) $(PY) $(PYTEST) -q --with-mpi -m "mpi and not slow"

test-serial: setup
	$(PY) $(PYTEST) -q --with-mpi

test-mpi: setup
	$(MPIRUN) $(PY) $(PYTEST) -q --with-mpi -m mpi

shapes-figure: setup
	$(PY) experiments/shapes_gallery.py

bench-pd: setup
	$(PY) experiments/bench/bench_pd.py

bench-contact: setup
	$(PY) experiments/bench/bench_contact.py

bench-accessibility-certified: setup
	$(PY) experiments/bench/bench_accessibility_certified.py

bench-accessibility-certified-3d: setup
	$(MPIRUN) $(PY) experiments/bench/bench_accessibility_certified3d.py

bench-peridem: setup
	$(PY) experiments/bench/bench_peridem.py $(PERIDEM_ARG)

bench-peridem-3d: setup
	$(PY) experiments/bench/bench_peridem.py --deck experiments/scenes/peridem/twop_circ_3D --legs 1000 4000 \
		--ranks 0 $(PERIDEM_ARG)

bench-paper-scene: setup
	$(PY) experiments/bench/bench_peridem.py --scene experiments/scenes/paper_crosses_400.toml --legs 200 600 \
		--settle-time 5.04e-3 --out experiments/bench/results/paper_scene.json

peridem-scenes: setup
	$(PY) experiments/peridem_scenes.py $(PERIDEM_ARG)

# HTML documentation under docs/_build/html; warnings are errors.
docs: setup
	$(PY) docs/generate.py --check
	$(PY) -m sphinx -W --keep-going -q -b html docs docs/_build/html
	@echo "docs: open docs/_build/html/index.html"

# Rewrite the generated tables and experiment pages of docs/ from the committed results.
docs-tables: setup
	$(PY) docs/generate.py
