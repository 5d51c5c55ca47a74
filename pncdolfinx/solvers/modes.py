"""Complex-frequency (resonant) modes of a device with PML: K x = omega^2 M x.

The PML stretch is frequency-scaled (sigma proportional to omega), so the truncated problem
is exactly this linear generalized eigenproblem at every frequency: no fixed-point
iteration on omega is needed. K and M are complex-symmetric; SLEPc solves it with
shift-and-invert about the target omega_0^2 (MUMPS LU). Resonances have complex
eigenfrequencies omega = omega_r + i omega_i with |omega_i| << omega_r and
Q = omega_r / (2 |omega_i|).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pncdolfinx import (
    _stack,  # noqa: F401  (must precede dolfinx/petsc4py/slepc4py)
    jitcache,
)

# isort: split

import dolfinx
import dolfinx.fem
import ufl
from slepc4py import SLEPc

from pncdolfinx.params import W_from_omega_hat, omega_hat_from_W
from pncdolfinx.solvers.lu import mark_symmetric, mumps_ksp

__all__ = ["Mode", "ModeNotFoundError", "complex_modes", "eigenpairs", "make_mode",
           "rank_modes"]


class ModeNotFoundError(RuntimeError):
    """No resonant mode was found near the requested frequency."""


@dataclass
class Mode:
    """A resonant mode.

    Attributes:
        omega: complex omega_hat = omega a / c_t.
        W: complex normalized frequency.
        Q: quality factor Re(omega) / (2 |Im(omega)|).
        fraction: share of the field energy int |u|^2 (physical region) in ``region``.
        u: the mode field, normalized to max |u| = 1 on the sampled physical region.
        parity: overlap with its mirror image through the cavity
            (:func:`pncdolfinx.analysis.symmetry.cavity_parity`: +1 even, -1 odd), or None
            where the device has no such mirror or it was not computed.
    """

    omega: complex
    W: complex
    Q: float
    fraction: float
    u: object
    parity: float | None = None

    def to_dict(self) -> dict:
        """JSON-ready summary (without the field)."""
        out = {"W_real": self.W.real, "W_imag": self.W.imag, "omega_real": self.omega.real,
               "omega_imag": self.omega.imag, "Q": self.Q, "fraction": self.fraction}
        if self.parity is not None:
            out["parity"] = float(self.parity)
        return out


def _energy(problem, u, groups) -> float:
    tags = tuple(problem.dm.cell_groups[g] for g in groups if g in problem.dm.cell_groups)
    if not tags:
        return 0.0
    form = ufl.inner(u, u) * problem.dm.measure("dx")(tags)
    local = dolfinx.fem.assemble_scalar(jitcache.form(form))
    return float(np.real(problem.comm.allreduce(local)))


def cavity_groups(problem) -> tuple[str, ...]:
    """The cell groups of every cavity of the problem's layout (none: an empty tuple)."""
    groups = problem.dm.cell_groups
    return tuple(c.name for c in problem.dm.layout.cavities if c.name in groups)


def complex_modes(problem, W_target: float, *, nev: int = 6,
                  region: str | tuple[str, ...] | None = None,
                  tol: float = 1e-10, max_it: int = 300, window: float = 0.02) -> list[Mode]:
    """Resonant modes of a :class:`~pncdolfinx.solvers.harmonic.HarmonicProblem` near W.

    Args:
        problem: the harmonic problem (its K, M, PML and boundary conditions are used).
        W_target: normalized frequency to look around.
        nev: number of eigenpairs.
        region: cell group (or groups) whose energy share ranks the modes; default every
            cavity of the layout (:func:`cavity_groups`: the hetero-structure's and the
            two-cavity raising filter's second cavity included).
        tol: SLEPc relative tolerance.
        max_it: SLEPc iteration limit.
        window: relative distance |W - W_target| / W_target within which modes are ranked
            by their energy share in ``region``.

    Returns:
        The modes within ``window`` of the target, by decreasing energy share in
        ``region`` (the cavity mode first), then the others by distance to the target.

    Raises:
        ModeNotFoundError: SLEPc converged no eigenpair near the target.
    """
    physical = [g for g in problem.dm.cell_groups if not g.startswith("pml_")]
    regions = (list(cavity_groups(problem)) if region is None
               else [region] if isinstance(region, str) else list(region))
    modes = []
    # (a low-memory problem: SLEPc shifts K in place instead of into a third matrix)
    inplace = getattr(problem, "low_memory", False)
    for omega, x in eigenpairs(problem.K, problem.M, problem.comm, W_target, nev=nev,
                               tol=tol, max_it=max_it, symmetric=problem.symmetric(),
                               inplace=inplace):
        u = dolfinx.fem.Function(problem.V, name="mode")
        u.x.petsc_vec.array[:] = x
        u.x.scatter_forward()
        total = _energy(problem, u, physical)
        share = _energy(problem, u, regions) / total if total > 0 else 0.0
        peak = problem.comm.allreduce(float(np.max(np.abs(u.x.array), initial=0.0)),
                                      op=_max_op())
        if peak > 0:
            u.x.array[:] /= peak
        modes.append(make_mode(omega, share, u))
    return rank_modes(modes, W_target, window)


def eigenpairs(K, M, comm, W_target: float, *, nev: int = 6, tol: float = 1e-10,
               max_it: int = 300, symmetric: bool = False,
               inplace: bool = False) -> list[tuple[complex, np.ndarray]]:
    """Eigenpairs K x = omega^2 M x nearest omega(W_target)^2 (shift-invert, MUMPS LU).

    Args:
        K: stiffness matrix (PETSc; complex symmetric with a PML).
        M: mass matrix (PETSc).
        comm: their communicator.
        W_target: normalized frequency to look around.
        nev: number of eigenpairs.
        tol: SLEPc relative tolerance.
        max_it: SLEPc iteration limit.
        symmetric: K and M are complex symmetric (K^T = K, PML included): the shifted
            operator is factored as L D L^T (about half the memory of its LU).
        inplace: SLEPc overwrites K with K - sigma M instead of building it in a new
            matrix (one matrix less in memory) and restores K after, up to round-off.

    Returns:
        ``(omega_hat, x)`` pairs, Re(omega_hat) >= 0, x the local part of the eigenvector.

    Raises:
        ModeNotFoundError: SLEPc converged no eigenpair near the target.
    """
    if not (np.isfinite(W_target) and W_target > 0):
        raise ValueError(f"target frequency W = {W_target!r} must lie in (0, inf)")
    if nev < 1:
        raise ValueError(f"nev = {nev} must be >= 1")
    lam0 = float(omega_hat_from_W(W_target)) ** 2
    eps = SLEPc.EPS().create(comm)
    eps.setOptionsPrefix("pnc_modes_")
    eps.setOperators(K, M)
    eps.setProblemType(SLEPc.EPS.ProblemType.GNHEP)
    eps.setDimensions(nev)
    eps.setTarget(lam0)
    eps.setWhichEigenpairs(SLEPc.EPS.Which.TARGET_MAGNITUDE)
    st = eps.getST()
    st.setType(SLEPc.ST.Type.SINVERT)
    st.setShift(lam0)
    if inplace:
        st.setMatMode(SLEPc.ST.MatMode.INPLACE)
    if symmetric:  # (the shifted operator K - sigma M is built by SLEPc from these)
        mark_symmetric(K, M)
    mumps_ksp(st.getKSP(), symmetric=symmetric)
    eps.setTolerances(tol, max_it)
    eps.setFromOptions()
    eps.solve()
    n = eps.getConverged()
    if n == 0:
        reason = eps.getConvergedReason()
        eps.destroy()
        raise ModeNotFoundError(f"no resonant mode converged near W = {W_target} "
                                f"(SLEPc reason {reason})")
    out = []
    x = K.createVecRight()
    for i in range(n):
        omega = np.sqrt(complex(eps.getEigenpair(i, x)))
        out.append((complex(-omega if omega.real < 0 else omega), x.array.copy()))
    eps.destroy()
    x.destroy()
    return out


def make_mode(omega: complex, fraction: float, u) -> Mode:
    """A :class:`Mode` of the complex omega_hat, with its Q and normalized frequency."""
    Q = omega.real / (2.0 * abs(omega.imag)) if omega.imag != 0 else float("inf")
    return Mode(complex(omega), complex(W_from_omega_hat(omega.real)
                                        + 1j * W_from_omega_hat(omega.imag)),
                float(Q), float(fraction), u)


def rank_modes(modes: list[Mode], W_target: float, window: float) -> list[Mode]:
    """Modes within ``window`` (relative) of the target first, by decreasing energy share.

    The others follow by distance to the target.
    """
    near = [m for m in modes if abs(m.W.real - W_target) <= window * W_target]
    far = [m for m in modes if m not in near]
    near.sort(key=lambda m: -m.fraction)
    far.sort(key=lambda m: abs(m.W.real - W_target))
    return near + far


def _max_op():
    from mpi4py import MPI

    return MPI.MAX
