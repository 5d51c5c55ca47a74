"""Import order of the FEniCSx stack.

The pip wheel ``dolfinx-solver-complex`` ships DOLFINx, PETSc and SLEPc behind a bootstrap
module, ``dolfinx_solver``, that has to be imported before ``dolfinx``, ``petsc4py`` or
``slepc4py``. Under conda the module is absent and nothing needs doing. Import this module
(``from pncdolfinx import _stack``) before any of those packages.
"""

try:  # pip route: orders mpi4py ahead of the vendored PETSc bindings
    import dolfinx_solver  # noqa: F401
except ImportError:  # conda route: upstream packages, no bootstrap needed
    pass

__all__: list[str] = []
