"""Fano line-shape fit: T(W) = A (q + e)^2 / (1 + e^2) + B, e = 2 (W - W0) / Gamma."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import least_squares

__all__ = ["FanoFit", "fano", "fit_fano"]


def fano(W, W0: float, gamma: float, q: float, A: float, B: float):
    """The Fano profile (q -> infinity: Lorentzian peak; q = 0: symmetric dip)."""
    e = 2.0 * (np.asarray(W, dtype=float) - W0) / gamma
    return A * (q + e) ** 2 / (1.0 + e**2) + B


@dataclass(frozen=True)
class FanoFit:
    """Fitted Fano parameters with one-sigma uncertainties (from the fit's covariance)."""

    W0: float
    gamma: float
    q: float
    A: float
    B: float
    dW0: float
    dgamma: float
    dq: float
    rms: float

    @property
    def Q(self) -> float:
        """Quality factor W0 / Gamma."""
        return self.W0 / self.gamma

    @property
    def dQ(self) -> float:
        """Uncertainty of Q."""
        return self.Q * np.hypot(self.dW0 / self.W0, self.dgamma / self.gamma)

    def to_dict(self) -> dict:
        """Plain dict (for JSON), with Q and dQ."""
        return {**asdict(self), "Q": self.Q, "dQ": self.dQ}


def fit_fano(W, T, *, W0: float | None = None, gamma: float | None = None) -> FanoFit:
    """Least-squares Fano fit of a sampled line.

    Args:
        W: frequencies (around one resonance: a few widths on each side).
        T: transmission at W.
        W0: starting guess of the resonance (default: the sample farthest from the median).
        gamma: starting guess of the width (default: a tenth of the range).

    Returns:
        The best of several fits started from different asymmetries q, normalized to A > 0
        (the profile is invariant under q -> -1/q with A -> -A q^2).
    """
    W, T = np.asarray(W, dtype=float), np.asarray(T, dtype=float)
    if len(W) < 6:
        raise ValueError(f"a Fano fit has 5 parameters: need at least 6 samples, got {len(W)}")
    scale = float(np.ptp(W))
    i_ext = int(np.argmax(np.abs(T - np.median(T))))
    W0 = float(W[i_ext]) if W0 is None else float(W0)
    gamma = 0.1 * scale if gamma is None else float(gamma)
    span = float(np.ptp(T)) or 1.0

    def resid(p):
        w0, lg, q, a, b = p
        return fano(W, w0, np.exp(lg), q, a, b) - T

    best = None
    for q0 in (0.0, 0.3, -0.3, 1.0, -1.0, 3.0, -3.0, 10.0):
        a0 = span / max(q0**2, 1.0) if abs(q0) > 1 else span
        b0 = float(np.max(T)) - a0 * q0**2 if abs(q0) <= 1 else float(np.min(T))
        x0 = [W0, np.log(gamma), q0, a0, b0]
        sol = least_squares(resid, x0, x_scale=[gamma, 1.0, 1.0, span, span], method="lm",
                            max_nfev=4000)
        if best is None or sol.cost < best.cost:
            best = sol
    w0, lg, q, a, b = best.x
    dof = max(len(W) - 5, 1)
    s2 = 2.0 * best.cost / dof
    try:
        cov = np.linalg.inv(best.jac.T @ best.jac) * s2
        err = np.sqrt(np.abs(np.diag(cov)))
    except np.linalg.LinAlgError:
        err = np.full(5, np.inf)
    g = float(np.exp(lg))
    dq = float(err[2])
    if a < 0 and q != 0:
        # (q, A, B) and (-1/q, -A q^2, B + A (1 + q^2)) are the same profile: report A > 0
        q, a, b, dq = -1.0 / q, -a * q**2, b + a * (1.0 + q**2), dq / q**2
    return FanoFit(float(w0), g, float(q), float(a), float(b), float(err[0]), float(err[1] * g),
                   dq, float(np.sqrt(2.0 * best.cost / len(W))))
