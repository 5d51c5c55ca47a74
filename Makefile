# The two commands of the README: `make demo` runs the default job, `make test` the tests.
# Both create the virtual environment (.venv) first when it is missing or out of date.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.pncdolfinx-installed

.PHONY: demo test test-fast lint bench clean-cache

$(STAMP): pyproject.toml tools/make-venv.sh
	tools/make-venv.sh $(VENV)
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/pnc mesh examples/drop_filter.toml -o results/demo

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -m "slow or not slow"

test-fast: $(STAMP)
	$(PY) -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	$(PY) benchmarks/mesh.py

clean-cache:
	find meshes -name '*.msh' -delete; find meshes -name '*.json' -delete
