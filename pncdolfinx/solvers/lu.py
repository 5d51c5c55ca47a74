"""The one MUMPS LU set-up of the package: direct solves and shift-invert spectral transforms.

Every factorization of the package goes through :func:`mumps_ksp`, so solver options
(ordering, memory, pivoting) are changed in one place.
"""

from __future__ import annotations

import numpy as np

from pncdolfinx import _stack  # noqa: F401  (must precede petsc4py)

# isort: split

from petsc4py import PETSc

__all__ = ["mumps_ksp", "mumps_lu", "mumps_solve", "scipy_to_petsc"]


def mumps_ksp(ksp, *, operator=None, prefix: str | None = None):
    """Make ``ksp`` a direct solve: PREONLY + LU by MUMPS (its operator set when given)."""
    if prefix is not None:
        ksp.setOptionsPrefix(prefix)
    if operator is not None:
        ksp.setOperators(operator)
    ksp.setType(PETSc.KSP.Type.PREONLY)
    pc = ksp.getPC()
    pc.setType(PETSc.PC.Type.LU)
    pc.setFactorSolverType("mumps")
    return ksp


def scipy_to_petsc(A, comm=None):
    """A serial PETSc AIJ matrix with the values of a scipy CSR matrix."""
    comm = comm or PETSc.COMM_SELF
    M = PETSc.Mat().createAIJ(size=A.shape, csr=(A.indptr, A.indices, A.data), comm=comm)
    M.assemble()
    return M


def mumps_lu(A):
    """A serial PETSc matrix of a scipy CSR matrix and its MUMPS LU (factored)."""
    M = scipy_to_petsc(A.tocsr())
    ksp = mumps_ksp(PETSc.KSP().create(PETSc.COMM_SELF), operator=M)
    ksp.setUp()
    return M, ksp


def mumps_solve(A, b: np.ndarray) -> np.ndarray:
    """Direct sparse solve of a scipy matrix with MUMPS (serial)."""
    M, ksp = mumps_lu(A)
    x, r = M.createVecRight(), M.createVecLeft()
    r.array[:] = b
    ksp.solve(r, x)
    if ksp.getConvergedReason() < 0:
        raise RuntimeError(f"the MUMPS solve failed (PETSc reason {ksp.getConvergedReason()})")
    out = x.array.copy()
    ksp.destroy()
    M.destroy()
    return out
