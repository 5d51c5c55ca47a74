# The two commands of the README: `make demo` runs the default job, `make test` the tests.
# Both create the virtual environment (.venv) first when it is missing or out of date.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.pncdolfinx-installed

.PHONY: demo test test-fast lint bench clean-cache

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

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -m "slow or not slow"

test-fast: $(STAMP)
	$(PY) -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	$(PY) benchmarks/mesh.py
	$(PY) benchmarks/bands.py
	$(PY) benchmarks/harmonic.py
	$(PY) benchmarks/optimize.py
	$(PY) benchmarks/evaluator.py

clean-cache:
	find meshes -name '*.msh' -delete; find meshes -name '*.json' -delete
