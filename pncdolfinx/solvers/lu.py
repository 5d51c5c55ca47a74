"""The one MUMPS LU set-up of the package: direct solves and shift-invert spectral transforms.

Every factorization of the package goes through :func:`mumps_ksp`, so solver options
(ordering, memory, pivoting) are changed in one place.
"""

from __future__ import annotations

import numpy as np

from pncdolfinx import _stack  # noqa: F401  (must precede petsc4py)

# isort: split

from petsc4py import PETSc

__all__ = ["PatternLU", "is_symmetric", "mark_symmetric", "mumps_ksp", "mumps_lu", "mumps_solve",
           "scipy_to_petsc"]


def mark_symmetric(*matrices) -> None:
    """Tell PETSc these matrices equal their transposes (no conjugation), for good."""
    for A in matrices:
        A.setOption(PETSc.Mat.Option.SYMMETRIC, True)
        A.setOption(PETSc.Mat.Option.SYMMETRY_ETERNAL, True)


def mumps_ksp(ksp, *, operator=None, prefix: str | None = None, symmetric: bool = False):
    """Make ``ksp`` a direct solve: PREONLY + LU by MUMPS (its operator set when given).

    ``symmetric``: the operator is complex symmetric (A^T = A, as every K - omega^2 M of the
    package, PML included): MUMPS factors it as L D L^T (Cholesky), about half the memory of
    its LU; the operator given here is marked symmetric.
    """
    if prefix is not None:
        ksp.setOptionsPrefix(prefix)
    if operator is not None:
        if symmetric:
            mark_symmetric(operator)
        ksp.setOperators(operator)
    ksp.setType(PETSc.KSP.Type.PREONLY)
    pc = ksp.getPC()
    pc.setType(PETSc.PC.Type.CHOLESKY if symmetric else PETSc.PC.Type.LU)
    pc.setFactorSolverType("mumps")
    return ksp


def scipy_to_petsc(A, comm=None):
    """A serial PETSc AIJ matrix with the values of a scipy CSR matrix."""
    comm = comm or PETSc.COMM_SELF
    M = PETSc.Mat().createAIJ(size=A.shape, csr=(A.indptr, A.indices, A.data), comm=comm)
    M.assemble()
    return M


def mumps_lu(A, *, symmetric: bool = False):
    """A serial PETSc matrix of a scipy CSR matrix and its MUMPS LU (factored).

    ``symmetric``: A is complex symmetric (A^T = A, as every operator K - omega^2 M of the
    package, PML included): MUMPS factors it as L D L^T (measured on the paper's in-plane
    exterior, 1e6 dofs, solved for its 960 Gamma columns: 13% less peak memory, the same
    time; ``benchmarks/condensation.py``).
    """
    M = scipy_to_petsc(A.tocsr())
    ksp = mumps_ksp(PETSc.KSP().create(PETSc.COMM_SELF), operator=M, symmetric=symmetric)
    ksp.setUp()
    return M, ksp


def is_symmetric(A, rtol: float = 1e-12) -> bool:
    """Whether a scipy sparse matrix equals its transpose (no conjugation) to ``rtol``."""
    scale = abs(A).max() if A.nnz else 0.0
    D = (A - A.T).tocsr()
    return D.nnz == 0 or abs(D).max() <= rtol * scale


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


class PatternLU:
    """MUMPS LU of a sequence of matrices that share one sparsity pattern (serial).

    The symbolic analysis (ordering, elimination tree) is done for the first matrix only;
    every later :meth:`factor` redoes the numeric factorization alone. The factors serve
    any number of :meth:`solve` calls, e.g. a forward and an adjoint solve.

    Args:
        indptr, indices: the CSR pattern (sorted column indices).
        symmetric: the matrices are (complex) symmetric, A^T = A: MUMPS factors them as
            L D L^T, about half the work of LU.
        amd: order by approximate minimum degree (faster on the small bordered cavity
            systems); ``False`` leaves MUMPS its default (nested dissection), far better
            on a whole device mesh.
    """

    def __init__(self, indptr: np.ndarray, indices: np.ndarray, *, symmetric: bool = False,
                 amd: bool = True):
        n = len(indptr) - 1
        self.indptr = np.asarray(indptr, dtype=PETSc.IntType)
        self.indices = np.asarray(indices, dtype=PETSc.IntType)
        self.A = PETSc.Mat().createAIJ(size=(n, n), csr=(self.indptr, self.indices,
                                                         np.zeros(len(indices), complex)),
                                       comm=PETSc.COMM_SELF)
        self.A.assemble()
        self.symmetric = symmetric
        self.ksp = mumps_ksp(PETSc.KSP().create(PETSc.COMM_SELF), operator=self.A,
                             symmetric=symmetric)
        pc = self.ksp.getPC()
        pc.setFactorSetUpSolverType()
        if amd:
            # approximate minimum degree: on the bordered cavity systems (a 2D mesh plus
            # one dense block) faster than MUMPS's default ordering here
            pc.getFactorMatrix().setMumpsIcntl(7, 0)
        self.x, self.b = self.A.createVecRight(), self.A.createVecLeft()
        self.factored = False

    def factor(self, data: np.ndarray) -> None:
        """Factor the matrix with these values on the pattern."""
        self.A.setValuesCSR(self.indptr, self.indices, data)
        self.A.assemble()
        self.ksp.setOperators(self.A)
        self.ksp.setUp()
        self.factored = True

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """A^-1 rhs with the current factors."""
        self.b.array[:] = rhs
        self.ksp.solve(self.b, self.x)
        if self.ksp.getConvergedReason() < 0:
            raise RuntimeError(f"the MUMPS solve failed (PETSc reason "
                               f"{self.ksp.getConvergedReason()})")
        return self.x.array.copy()

    def destroy(self) -> None:
        """Free the PETSc objects."""
        self.ksp.destroy()
        self.A.destroy()
