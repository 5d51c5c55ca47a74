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

A system that commutes with a mirror (a mirror-symmetric exterior mesh glued to a
mirror-symmetric design, :class:`MirrorSplit`) splits into its even and odd halves: two
factorizations of n/2, a quarter of the flops.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sl
from scipy.linalg import lapack

__all__ = ["MirrorSplit", "solve_refined"]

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


class MirrorSplit:
    """Solve a dense system that commutes with a signed mirror as its even and odd halves.

    The mirror maps dof i to dof pi(i) with the sign s_i (the image of a field value:
    -1 for the x-component of an in-plane displacement reflected about a vertical line,
    +1 for the other components and the scalar SH field; a dof on the mirror line is its
    own image). A matrix T with T[i, j] = s_i s_j T[pi(i), pi(j)] (an operator that
    commutes with the mirror) is block-diagonal in the orthonormal basis of even vectors
    (delta_i + s_i delta_pi(i)) / sqrt 2 and odd ones (delta_i - s_i delta_pi(i)) / sqrt 2
    (a dof on the line: delta_i, even if s_i = 1, odd otherwise). With i over one dof of
    each pair (and the line's), the blocks are

        T_e = D (T[i, i'] + s_i' T[i, pi(i')]) D,  T_o = D (T[i, i'] - s_i' T[i, pi(i')]) D

    with D = 1 on a pair and 1/sqrt 2 on the line, so two gathers of (n/2)^2 entries each
    replace the factorization of T by two of half its size. The coupling between the
    halves, zero in exact arithmetic, is dropped: T's departure from commuting (the
    round-off of its assembly) is the error this adds.

    Args:
        coords: (n, 2) positions of the dofs (a vector field: one row per component).
        comp: (n,) component of each dof (0 for a scalar field).
        xm: the mirror line x = xm.
        vector: the dofs are an in-plane vector field (component 0, u_x, changes sign).
        tol: the distance within which a dof's image is a dof.

    Raises:
        ValueError: when a dof's image is not a dof (the mesh is not mirror symmetric).
    """

    def __init__(self, coords: np.ndarray, comp: np.ndarray, xm: float, *, vector: bool,
                 tol: float = 1e-9):
        from scipy.spatial import cKDTree

        coords, comp = np.asarray(coords, dtype=float)[:, :2], np.asarray(comp)
        n = len(coords)
        image = np.column_stack([2 * xm - coords[:, 0], coords[:, 1]])
        # the image of each dof: the dof of the same component at the mirrored position
        key = np.zeros_like(coords)  # (the components kept apart: an offset each)
        key[:, 1] = comp * 1e6
        dist, pi = cKDTree(coords + key).query(image + key)
        if n and (dist.max() > tol or not np.array_equal(comp[pi], comp)
                  or not np.array_equal(pi[pi], np.arange(n))):
            raise ValueError("MirrorSplit: the dofs are not mirror symmetric about "
                             f"x = {xm} (largest distance of an image to a dof: "
                             f"{dist.max():.3g})")
        sign = np.where(vector & (comp == 0), -1.0, 1.0)
        self.n = n
        rep = np.flatnonzero(np.arange(n) <= pi)  # one dof of each pair, and the line's
        line = pi[rep] == rep
        # the representatives ordered [odd line dofs, pairs, even line dofs], so that each
        # half is one contiguous block of the two gathered (n/2)^2 blocks
        r = np.concatenate([rep[line & (sign[rep] < 0)], rep[~line], rep[line & (sign[rep] > 0)]])
        m, n_odd_line = len(r), int((line & (sign[rep] < 0)).sum())
        self._r, self._pr, self._s = r, pi[r], sign[r]
        self._flat_a = (r[:, None] * n + r[None, :]).ravel()  # T[r, r] as np.take indices
        self._flat_b = (r[:, None] * n + pi[r][None, :]).ravel()  # T[r, pi(r)]
        d = np.where(pi[r] == r, np.sqrt(0.5), 1.0)
        self._m = m
        self._even = slice(n_odd_line, m)
        self._odd = slice(0, n_odd_line + int((~line).sum()))
        self._dd = {"even": np.outer(d[self._even], d[self._even]),
                    "odd": np.outer(d[self._odd], d[self._odd])}
        self._d = d
        if sum(self.sizes()) != n:
            raise RuntimeError("MirrorSplit: the halves do not add up to the system")

    def sizes(self) -> tuple[int, int]:
        """The even and the odd half's size."""
        return (self._even.stop - self._even.start, self._odd.stop - self._odd.start)

    def solve(self, T: np.ndarray, g: np.ndarray, *, symmetric: bool = False,
              stats: dict | None = None) -> np.ndarray:
        """``T x = g`` by its halves (each by :func:`solve_refined`); complex128."""
        T, g = np.ascontiguousarray(T), np.asarray(g, dtype=complex)
        m = self._m
        A = np.take(T, self._flat_a).reshape(m, m)
        C = np.take(T, self._flat_b).reshape(m, m)
        C *= self._s  # s_i' T[i, pi(i')]
        x = np.zeros(self.n, dtype=complex)
        steps = []
        for name, block, t in (("even", self._even, 1.0), ("odd", self._odd, -1.0)):
            if block.stop == block.start:
                continue
            half = A[block, block] + t * C[block, block]
            half *= self._dd[name]
            i, j = self._r[block], self._pr[block]
            tj = t * self._s[block]  # the basis vector's sign on the image dof
            c = self._d[block] / np.sqrt(2.0)  # its weight on dof i (tj times it on pi(i))
            one = {}
            y = solve_refined(half, c * (g[i] + tj * g[j]), symmetric=symmetric, stats=one)
            x[i] += c * y
            x[j] += tj * c * y
            steps.append(one)
        if stats is not None:
            stats.update(steps=max((s["steps"] for s in steps), default=0),
                         fallback=any(s["fallback"] for s in steps))
        return x
