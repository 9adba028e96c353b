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

.PHONY: setup demo test test-serial test-mpi shapes-figure bench-pd bench-contact bench-accessibility bench-peridem bench-paper-scene peridem-scenes

setup:
	@bash tools/setup.sh

demo: setup
	$(MPIRUN) $(VENV)/bin/perifem demo --out results/demo

test: setup
	$(PY) $(PYTEST) -q --with-mpi
	$(MPIRUN) $(PY) $(PYTEST) -q --with-mpi -m mpi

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

bench-peridem: setup
	$(PY) experiments/bench/bench_peridem.py $(PERIDEM_ARG)

bench-paper-scene: setup
	$(PY) experiments/bench/bench_peridem.py --scene experiments/scenes/paper_crosses_400.toml --legs 200 600 \
		--settle-time 5.04e-3 --out experiments/bench/results/paper_scene.json

peridem-scenes: setup
	$(PY) experiments/peridem_scenes.py $(PERIDEM_ARG)

bench-tables: setup
	$(PY) experiments/bench/tables.py
