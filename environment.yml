# Conda route (research workstations, clusters). The pip route (README) is what CI uses.
#   conda env create -f environment.yml && conda activate pncdolfinx
#   pip install -e . --no-deps
name: pncdolfinx
channels:
  - conda-forge
dependencies:
  - python>=3.12
  - fenics-dolfinx=0.11
  - petsc=*=complex*
  - petsc4py
  - slepc=*=complex*
  - slepc4py
  - mumps-mpi
  - mpich
  - mpi4py
  - gmsh
  - python-gmsh
  - numpy
  - scipy
  - matplotlib
  - pyvista
  - nlopt
  - threadpoolctl
  - pytest
  - pytest-xdist
  - ruff
  - pyyaml
  - pip
