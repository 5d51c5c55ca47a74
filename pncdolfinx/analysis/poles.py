"""Pole-guided sampling of a complex response: find every resonance, resolve each one.

A transmission sampled on a uniform grid misses a resonance narrower than the step, and a
resonance inside a broader one shows as one line. The complex output amplitude t(W) is
near its resonances a low-degree rational function, so an AAA fit of a few samples already
has a pole at each resonance, narrow or not. After every round of solves the samples are
fitted again, and new samples go around every physical pole in the window whose FWHM
(W0 / Q) holds fewer than ``min_samples`` of them, until each is resolved or the budget is
spent. Spurious AAA poles (Froissart doublets: a pole and a zero that nearly cancel) carry a
negligible residue and are dropped.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from pncdolfinx.analysis.rational import aaa

__all__ = ["Pole", "fit_poles", "pole_points", "sample_poles"]


@dataclass(frozen=True)
class Pole:
    """A resonance of the fitted response.

    Attributes:
        W0: resonance frequency (real part of the pole).
        Q: W0 / (2 |Im|).
        strength: |residue| / |Im| relative to the response's scale: the depth it carves.
        samples_in_fwhm: samples within W0 +- W0 / (2 Q).
    """

    W0: float
    Q: float
    strength: float
    samples_in_fwhm: int

    @property
    def fwhm(self) -> float:
        """Full width at half maximum, W0 / Q."""
        return self.W0 / self.Q

    def resolved(self, min_samples: int) -> bool:
        """Whether its FWHM holds at least ``min_samples`` samples."""
        return self.samples_in_fwhm >= min_samples

    def to_dict(self, min_samples: int = 5) -> dict:
        """JSON-ready dict, with the ``resolved`` flag."""
        return {**asdict(self), "fwhm": self.fwhm, "resolved": self.resolved(min_samples)}


def fit_poles(W, t, W_min: float, W_max: float, *, max_q: float = 1e7,
              min_strength: float = 1e-3) -> list[Pole]:
    """Physical poles of an AAA fit of samples t(W) with real part in [W_min, W_max].

    Args:
        W: sample frequencies.
        t: complex samples there.
        W_min: lower end of the window.
        W_max: upper end of the window.
        max_q: poles of higher Q are dropped (below the sweep's resolution).
        min_strength: poles whose |residue| / |Im| is below this fraction of max |t| are
            dropped (Froissart doublets of the fit, not resonances).
    """
    W = np.asarray(W, dtype=float)
    t = np.asarray(t, dtype=complex)
    order = np.argsort(W)
    W, t = W[order], t[order]
    if len(W) < 4:
        return []
    r = aaa(W, t, tol=1e-11, max_terms=min(24, len(W) // 2 + 1))
    scale = float(np.max(np.abs(t)))
    out = []
    for p in r.poles():
        if not (W_min <= p.real <= W_max) or p.imag == 0:
            continue
        q = p.real / (2 * abs(p.imag))
        if q > max_q or q < 1.0:
            continue
        # residue of the barycentric form: n(p) / d'(p)
        c = 1.0 / (p - r.support)
        res = (c @ (r.weights * r.values)) / (-(c**2) @ r.weights)
        strength = abs(res) / abs(p.imag) / scale
        if strength < min_strength:
            continue
        half = 0.5 * p.real / q
        n_in = int(np.sum(np.abs(W - p.real) <= half))
        out.append(Pole(float(p.real), float(q), float(strength), n_in))
    return sorted(out, key=lambda x: x.W0)


def pole_points(W, poles: list[Pole], *, min_samples: int = 5, n_new: int = 6
                ) -> np.ndarray:
    """New frequencies around every pole whose FWHM holds fewer than ``min_samples``.

    ``min_samples`` points inside the FWHM and ``n_new`` - 2 on its flanks (out to
    1.5 FWHM), none closer than 1e-3 FWHM to an existing sample.
    """
    W = np.asarray(W, dtype=float)
    new: list[float] = []
    flanks = np.linspace(0.8, 1.5, max(1, (n_new - 2) // 2))
    offsets = np.concatenate([np.linspace(-0.45, 0.45, min_samples), flanks, -flanks])
    for p in poles:
        if p.resolved(min_samples):
            continue
        half = p.fwhm
        tol = 1e-3 * half
        for w in p.W0 + offsets * half:
            if np.min(np.abs(W - w)) > tol and all(abs(w - x) > tol for x in new):
                new.append(float(w))
    return np.array(sorted(new))


def sample_poles(f, W_min: float, W_max: float, *, n_initial: int = 13,
                 max_solves: int = 60, min_samples: int = 5, max_q: float = 1e7,
                 extra=()) -> tuple[np.ndarray, np.ndarray, list[Pole]]:
    """Sample a complex response f(W) until every pole in the window is resolved.

    Returns:
        The sorted frequencies, the values there, and the poles of the last fit.
    """
    W = list(np.unique(np.concatenate([np.linspace(W_min, W_max, n_initial),
                                       np.asarray(extra, dtype=float)])))
    t = [complex(f(w)) for w in W]
    poles: list[Pole] = []
    while len(W) < max_solves:
        poles = fit_poles(W, t, W_min, W_max, max_q=max_q)
        new = pole_points(W, poles, min_samples=min_samples)
        if not len(new):
            break
        for w in new[: max_solves - len(W)]:
            W.append(float(w))
            t.append(complex(f(w)))
    order = np.argsort(W)
    W_arr, t_arr = np.array(W)[order], np.array(t)[order]
    return W_arr, t_arr, fit_poles(W_arr, t_arr, W_min, W_max, max_q=max_q)
