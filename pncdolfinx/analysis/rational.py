"""AAA rational approximation of sampled complex responses; its poles give W0 and Q.

The adaptive Antoulas-Anderson algorithm (Nakatsukasa, Sete & Trefethen, SIAM J. Sci.
Comput. 40, 2018) in barycentric form, written from the paper. A complex transmission
t(W) sampled at a few real frequencies is approximated by r(W) = n(W)/d(W); the poles of r
near the real axis are the resonances, W_pole = W0 + i W0 / (2 Q) for the e^{+i omega t}
convention (poles in the upper half plane for decaying modes in this sign convention are
reported with |Im|).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

__all__ = ["AAA", "aaa", "resonances_from_poles"]


@dataclass
class AAA:
    """A barycentric rational approximant r(z) = sum w f / (z - s) / sum w / (z - s)."""

    support: np.ndarray
    values: np.ndarray
    weights: np.ndarray
    errors: list[float]

    def __call__(self, z):
        """Evaluate r at z (array)."""
        z = np.asarray(z, dtype=complex)
        zz = z.ravel()
        with np.errstate(divide="ignore", invalid="ignore"):
            C = 1.0 / (zz[:, None] - self.support[None, :])
            r = (C @ (self.weights * self.values)) / (C @ self.weights)
        for k, s in enumerate(self.support):  # exact at the support points
            r[zz == s] = self.values[k]
        return r.reshape(z.shape)

    def poles(self) -> np.ndarray:
        """Poles of r: eigenvalues of the arrowhead pencil (degenerate ones removed)."""
        m = len(self.support)
        E = np.zeros((m + 1, m + 1), dtype=complex)
        E[0, 1:] = self.weights
        E[1:, 0] = 1.0
        E[1:, 1:] = np.diag(self.support)
        B = np.eye(m + 1, dtype=complex)
        B[0, 0] = 0.0
        ev = scipy.linalg.eigvals(E, B)
        return ev[np.isfinite(ev)]


def aaa(z, f, *, tol: float = 1e-13, max_terms: int = 100) -> AAA:
    """AAA approximation of samples f(z).

    Args:
        z: sample points (real frequencies), distinct.
        f: complex samples.
        tol: stop when the max error on the samples is below tol * max |f|.
        max_terms: largest number of support points.
    """
    z = np.asarray(z, dtype=complex).ravel()
    f = np.asarray(f, dtype=complex).ravel()
    if z.shape != f.shape or len(z) < 2:
        raise ValueError("aaa needs at least 2 samples z, f of equal length")
    mask = np.ones(len(z), dtype=bool)
    r = np.full(len(z), np.mean(f))
    sup, val = [], []
    errors = []
    w = np.zeros(0, dtype=complex)
    for _ in range(min(max_terms, len(z) - 1)):
        j = int(np.argmax(np.abs(f - r) * mask))
        sup.append(z[j])
        val.append(f[j])
        mask[j] = False
        s, v = np.array(sup), np.array(val)
        C = 1.0 / (z[mask][:, None] - s[None, :])
        L = (f[mask][:, None] - v[None, :]) * C
        _, _, vh = np.linalg.svd(L, full_matrices=False)
        w = vh[-1].conj()
        r = f.copy()
        r[mask] = (C @ (w * v)) / (C @ w)
        err = float(np.max(np.abs(f - r)))
        errors.append(err)
        if err <= tol * np.max(np.abs(f)):
            break
    return AAA(np.array(sup), np.array(val), w, errors)


def resonances_from_poles(poles, W_min: float, W_max: float, *, max_rel_imag: float = 0.05):
    """(W0, Q) of the poles whose real part lies in [W_min, W_max], sorted by Q (high first).

    Q = Re(W_pole) / (2 |Im(W_pole)|); poles far from the real axis (|Im| > max_rel_imag *
    Re) are spurious for a resonance and dropped.
    """
    p = np.asarray(poles, dtype=complex)
    keep = (p.real >= W_min) & (p.real <= W_max) & (np.abs(p.imag) > 0) & (
        np.abs(p.imag) < max_rel_imag * np.abs(p.real))
    out = [(float(x.real), float(x.real / (2 * abs(x.imag)))) for x in p[keep]]
    return sorted(out, key=lambda t: -t[1])
