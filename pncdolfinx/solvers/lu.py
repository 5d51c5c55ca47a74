"""The one MUMPS LU set-up of the package: direct solves and shift-invert spectral transforms.

Every factorization of the package goes through :func:`mumps_ksp`, so solver options
(ordering, memory, pivoting) are changed in one place.

Out of core: with :func:`set_out_of_core` (or ``$PNC_OUT_OF_CORE`` naming a folder) every
factorization that follows writes its factors to files in that folder (MUMPS ICNTL(22) = 1)
instead of keeping them in memory: MUMPS then holds only its working space (its analysis
of the P3 model of Fig. 11, 5.4 M dofs, estimated 9.1 GB for the factorization in core and
2.7 GB out of core, both ranks together). Each solve reads the factors back, so a sweep
runs slower. The sparse matrices themselves (K, M, A(omega), their copies inside PETSc and
MUMPS) stay in memory: for that P3 model they, not the factors, are what did not fit in
24 GB, until the low-memory route (``DeviceModel(..., low_memory=True)``, one matrix at a
time) made it fit, with 14.7 GB at its peak. MUMPS deletes a factorization's files when
it is freed; a killed run leaves them (``*_mumps_*``) in the folder.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from pncdolfinx import _stack  # noqa: F401  (must precede petsc4py)
from pncdolfinx.params import ParameterError

# isort: split

from petsc4py import PETSc

__all__ = ["OUT_OF_CORE_ENV", "PatternLU", "factor_failure", "is_symmetric", "mark_symmetric",
           "mumps_error", "mumps_ksp", "mumps_lu", "mumps_solve", "out_of_core", "scipy_to_petsc",
           "set_out_of_core"]

#: The environment variable that turns the out-of-core factorizations on (a folder).
OUT_OF_CORE_ENV = "PNC_OUT_OF_CORE"
_ooc = {"folder": None, "prefixes": set()}


def set_out_of_core(folder) -> Path | None:
    """Factor out of core, with the factors' files in ``folder`` (``None``: in memory again).

    Applies to every factorization set up after the call, in this process (call it on
    every rank). The folder is created if needed and must be writable.

    Returns:
        The folder (absolute), or ``None``.

    Raises:
        ParameterError: the folder cannot be created or written to.
    """
    if folder is None or str(folder) == "":
        _ooc["folder"] = None
        opts = PETSc.Options()
        for prefix in _ooc["prefixes"]:
            opts.delValue(f"{prefix}mat_mumps_icntl_22")
        _ooc["prefixes"].clear()
        return None
    path = Path(folder).expanduser().absolute()
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".pnc-ooc-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        why = e.strerror or e
        raise ParameterError(f"out-of-core folder {path}: cannot write there ({why})") from None
    os.environ["MUMPS_OOC_TMPDIR"] = str(path)  # read by MUMPS at each factorization
    _ooc["folder"] = path
    return path


def out_of_core() -> Path | None:
    """The out-of-core folder in use (``$PNC_OUT_OF_CORE`` on first use), or ``None``."""
    if _ooc["folder"] is None and os.environ.get(OUT_OF_CORE_ENV):
        set_out_of_core(os.environ[OUT_OF_CORE_ENV])
    return _ooc["folder"]


#: MUMPS INFOG(1) codes a user can act on (the MUMPS users' guide, section "Error
#: diagnostics").
_MUMPS_ERRORS = {
    -6: "the matrix is structurally singular",
    -9: "MUMPS's workspace was too small",
    -10: "the matrix is numerically singular",
    -13: "MUMPS could not allocate its memory (the factors do not fit)",
    -19: "the factors do not fit in the memory MUMPS was allowed",
    -90: "MUMPS could not write its out-of-core files",
}


def mumps_error(ksp) -> int | None:
    """INFOG(1) of the MUMPS factor of ``ksp`` (0: fine), ``None`` when there is none."""
    try:
        return int(ksp.getPC().getFactorMatrix().getMumpsInfog(1))
    except PETSc.Error:
        return None


def factor_failure(ksp, what: str, detail: str = "") -> RuntimeError:
    """A readable error for a failed MUMPS factorization or solve of ``ksp``.

    Names the MUMPS error code and what it means, and what to try: out of core (for the
    memory errors) or, out of core already, the folder and its free space.
    """
    code = mumps_error(ksp)
    why = _MUMPS_ERRORS.get(code, "")
    msg = f"{what} failed" + (f" ({detail})" if detail else "")
    if code:
        msg += f": MUMPS error {code}" + (f", {why}" if why else "")
    folder = _ooc["folder"]
    if folder is not None:
        free = shutil.disk_usage(folder).free / 2**30
        msg += f"; out of core, its factors are written to {folder} ({free:.1f} GiB free)"
    elif code in (-9, -13, -19):
        msg += f"; factor out of core to save memory: ${OUT_OF_CORE_ENV}=FOLDER"
    elif code in (-6, -10):
        msg += "; the operator may be singular at this frequency"
    return RuntimeError(msg)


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
    if out_of_core() is not None:
        # (an option of the factor's prefix, the KSP's: MUMPS reads it when it factors,
        # which for a SLEPc spectral transform happens inside the eigensolve)
        prefix = ksp.getOptionsPrefix() or ""
        PETSc.Options().setValue(f"{prefix}mat_mumps_icntl_22", 1)
        _ooc["prefixes"].add(prefix)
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
