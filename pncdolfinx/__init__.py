"""pncdolfinx: inverse design of phononic-crystal wave filters with FEniCSx.

Importing the package is cheap: gmsh, DOLFINx, pyvista and matplotlib load lazily in the
modules that need them. When the ``dolfinx-solver-complex`` wheel is installed, its
``dolfinx_solver`` bootstrap must run before ``dolfinx``/``petsc4py`` are imported; the
:mod:`pncdolfinx._stack` helper does that and every module that touches DOLFINx uses it.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
