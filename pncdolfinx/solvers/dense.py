"""Dense solves of the pixel evaluator's Gamma system: single-precision LU, refined in double.

The Gamma system (480 dofs SH, 960 in-plane on the 60 x 60 grid) is factored once per
candidate, so its factorization is a third of an SH candidate's time. LU in complex64 runs
about twice as fast as in complex128 (half the bytes, twice the SIMD lanes). Iterative
refinement with residuals in complex128 recovers a double-precision solution, as LAPACK's
``zcgesv`` does: it stops when the residual is at double round-off,

    ||g - T x||_inf <= ||x||_inf ||T||_inf eps sqrt(n),

a backward error as small as the double LU's. Each step gains about a factor
cond(T) eps_single, so a system too ill-conditioned for single precision (a candidate on a
resonance of Q ~ 1e7) does not converge in the allowed steps and is solved again in double:
the result is never worse than the plain double solve.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sl
from scipy.linalg import lapack

__all__ = ["solve_refined"]

_EPS = np.finfo(np.float64).eps


def solve_refined(T: np.ndarray, g: np.ndarray, *, symmetric: bool = False,
                  max_steps: int = 30, stats: dict | None = None) -> np.ndarray:
    """Solve ``T x = g`` (complex, dense, square) to double-precision backward error.

    Args:
        T: the matrix (not modified).
        g: the right-hand side (one vector).
        symmetric: T is complex-symmetric (the fallback then uses LDL^T).
        max_steps: refinement steps before falling back to a complex128 solve.
        stats: if given, gets ``steps`` (refinement steps taken) and ``fallback`` (bool).

    Returns:
        The solution, complex128.
    """
    T = np.asarray(T)
    g = np.asarray(g, dtype=complex)
    n = len(g)
    # LAPACK wants column-major: T^T is T's memory as it is (and the same matrix when T
    # is symmetric); otherwise copy
    a = (T.T.astype(np.complex64, order="F") if symmetric
         else np.asfortranarray(T, dtype=np.complex64))
    tol = np.abs(a).sum(axis=0 if symmetric else 1).max() * _EPS * np.sqrt(n)  # ||T||_inf
    lu, piv, info = lapack.cgetrf(a, overwrite_a=1)
    steps, done = 0, False
    if info == 0:
        x = lapack.cgetrs(lu, piv, g.astype(np.complex64))[0].astype(complex)
        while steps <= max_steps and np.isfinite(x).all():
            r = g - T @ x
            rn = np.abs(r).max()
            if rn <= np.abs(x).max() * tol:
                done = True
                break
            # scaled to O(1) before the cast, so that complex64 neither under- nor overflows
            x += rn * lapack.cgetrs(lu, piv, (r / rn).astype(np.complex64))[0]
            steps += 1
    if not done:
        x = sl.solve(T, g, check_finite=False, assume_a="sym" if symmetric else "gen")
    if stats is not None:
        stats.update(steps=steps, fallback=not done)
    return x
