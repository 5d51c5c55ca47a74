# The two commands of the README: `make demo` runs the default job, `make test` the tests.
# Both create the virtual environment (.venv) first when it is missing or out of date.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.pncdolfinx-installed

.PHONY: demo test test-fast test-paper lint bench clean-cache

$(STAMP): pyproject.toml tools/make-venv.sh
	tools/make-venv.sh $(VENV)
	touch $(STAMP)

# The default job: the paper's 21a x 14.7a SH drop filter with a simple cavity (a filled
# lattice cell next to the guide): mesh picture, adaptive transmission spectrum with its
# Q factors (FWHM, Fano, rational fit, cavity intensity, complex eigenfrequency) and the
# field at the dip, on 2 MPI ranks. A few minutes on 2 cores.
demo: $(STAMP)
	$(VENV)/bin/pnc mesh examples/spectrum_sh.toml -o results/demo
	$(VENV)/bin/mpiexec -n 2 $(VENV)/bin/pnc spectrum examples/spectrum_sh.toml -o results/demo

# two pytest workers (one per core of the CI machine, one BLAS thread each); the mesh
# cache of a run is shared by its workers; tests of one xdist_group run on one worker, one
# after the other (the committed designs' solves)
test: $(STAMP)
	$(VENV)/bin/ruff check .
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) -m pytest -m "not paper" -n 2 --dist loadgroup --durations=20

test-fast: $(STAMP)
	$(PY) -m pytest

# checks on the paper's full-size device, and the re-solves of the committed designs that
# CI leaves out (about three hours; not part of CI)
test-paper: $(STAMP)
	$(PY) -m pytest -m paper

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	$(PY) benchmarks/mesh.py
	$(PY) benchmarks/bands.py
	$(PY) benchmarks/harmonic.py
	$(PY) benchmarks/optimize.py
	$(PY) benchmarks/evaluator.py
	$(PY) benchmarks/free_models.py
	$(PY) benchmarks/out_of_core.py
	$(PY) benchmarks/low_memory.py

clean-cache:
	find meshes -name '*.msh' -delete; find meshes -name '*.json' -delete
