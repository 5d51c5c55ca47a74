"""Single-precision LU refined in double (the pixel evaluator's Gamma solve)."""

import numpy as np
import pytest
import scipy.linalg as sl

from pncdolfinx.solvers.dense import MirrorSplit, solve_refined


def _symmetric(n: int, cond: float, seed: int) -> np.ndarray:
    """A complex-symmetric matrix with singular values log-spaced over ``cond``."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n)))
    s = np.logspace(0, -np.log10(cond), n) * np.exp(1j * rng.uniform(0, 2 * np.pi, n))
    return (Q * s) @ Q.T  # Q diag(s) Q^T: complex-symmetric, Takagi values |s|


def test_refinement_reaches_the_double_solve():
    """Backward error at double round-off, and the forward error of the double LU."""
    rng = np.random.default_rng(0)
    for cond in (1e2, 1e6):
        T = _symmetric(200, cond, seed=1)
        g = rng.standard_normal(200) + 1j * rng.standard_normal(200)
        stats = {}
        x = solve_refined(T, g, symmetric=True, stats=stats)
        assert not stats["fallback"] and stats["steps"] >= 1
        ref = sl.solve(T, g)
        backward = np.abs(g - T @ x).max() / (np.abs(T).sum(axis=1).max() * np.abs(x).max())
        assert backward <= np.finfo(float).eps * np.sqrt(200)
        # single precision alone would be off by about cond * 6e-8
        assert np.abs(x - ref).max() <= 50 * cond * np.finfo(float).eps * np.abs(ref).max()
    # a general (non-symmetric) matrix
    T = _symmetric(150, 1e4, seed=4) @ np.diag(rng.uniform(0.5, 2.0, 150))
    g = rng.standard_normal(150) + 0j
    x = solve_refined(T, g)
    assert np.abs(x - sl.solve(T, g)).max() <= 1e-10 * np.abs(x).max()


def test_too_ill_conditioned_for_single_precision_falls_back():
    """cond ~ 1e12: single precision cannot converge; the result is the double solve's."""
    T = _symmetric(120, 1e12, seed=2)
    g = np.random.default_rng(3).standard_normal(120) + 0j
    stats = {}
    x = solve_refined(T, g, symmetric=True, stats=stats)
    assert stats["fallback"]
    ref = sl.solve(T, g, assume_a="sym")
    assert np.abs(x - ref).max() <= 1e-12 * np.abs(ref).max()


def _mirror_dofs(vector: bool):
    """Dofs on a mirror-symmetric set of points about x = 1 (three on the line)."""
    rng = np.random.default_rng(7)
    right = np.column_stack([1 + rng.uniform(0.1, 1, 40), rng.uniform(0, 1, 40)])
    on = np.column_stack([np.ones(3), [0.2, 0.5, 0.9]])
    pts = np.concatenate([right, on, np.column_stack([2 - right[:, 0], right[:, 1]])])
    pts = pts[rng.permutation(len(pts))]  # (no order to rely on)
    bs = 2 if vector else 1
    return np.repeat(pts, bs, axis=0), np.tile(np.arange(bs), len(pts))


@pytest.mark.parametrize("vector", [False, True])
def test_mirror_split_solves_a_commuting_system_by_its_halves(vector):
    """A complex-symmetric T that commutes with the signed mirror, solved as two halves,
    equals the full solve; the halves' sizes count the line's dofs by their parity."""
    coords, comp = _mirror_dofs(vector)
    n = len(coords)
    ms = MirrorSplit(coords, comp, 1.0, vector=vector)
    # the signed mirror as a matrix, independently: P e_i = s_i e_pi(i)
    image = np.column_stack([2 - coords[:, 0], coords[:, 1]])
    P = np.zeros((n, n))
    for i in range(n):
        j = np.flatnonzero((np.abs(coords - image[i]).max(axis=1) < 1e-12) & (comp == comp[i]))
        P[j[0], i] = -1.0 if vector and comp[i] == 0 else 1.0
    T0 = _symmetric(n, 1e3, seed=5)
    T = T0 + P @ T0 @ P.T  # commutes with P, still complex-symmetric
    assert np.abs(T @ P - P @ T).max() < 1e-12
    g = np.random.default_rng(8).standard_normal(n) + 1j
    stats = {}
    x = ms.solve(T, g, symmetric=True, stats=stats)
    assert np.abs(x - sl.solve(T, g)).max() <= 1e-11 * np.abs(x).max()
    assert not stats["fallback"]
    # 3 line points: SH all even; in-plane u_x odd and u_y even on the line
    assert ms.sizes() == ((43, 40) if not vector else (83, 83))
    # a system that does not commute is not what the halves solve
    x = ms.solve(T0, g)
    assert np.abs(x - sl.solve(T0, g)).max() > 1e-3 * np.abs(x).max()


def test_mirror_split_refuses_dofs_without_their_images():
    coords, comp = _mirror_dofs(False)
    coords = coords.copy()
    coords[0, 1] += 1e-3
    with pytest.raises(ValueError, match="not mirror symmetric about x = 1.0"):
        MirrorSplit(coords, comp, 1.0, vector=False)
