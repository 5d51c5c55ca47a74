"""Single-precision LU refined in double (the pixel evaluator's Gamma solve)."""

import numpy as np
import scipy.linalg as sl

from pncdolfinx.solvers.dense import solve_refined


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
