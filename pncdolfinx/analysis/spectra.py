"""Resonances of sampled transmission spectra: position, FWHM, Q, efficiency."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.optimize import brentq
from scipy.signal import find_peaks

__all__ = ["Resonance", "find_resonances", "refinement_points"]


@dataclass(frozen=True)
class Resonance:
    """A dip or a peak of T(W).

    Attributes:
        kind: ``"dip"`` (drop filter) or ``"peak"`` (raising filter).
        W0: frequency of the extremum (interpolated between the samples around it).
        T0: transmission there.
        fwhm: full width at half depth (half height), interpolated between samples.
        Q: W0 / fwhm.
        efficiency: drop efficiency 1 - T0 for a dip, raising efficiency T0 for a peak.
        samples_in_fwhm: number of samples inside the FWHM.
        W_left, W_right: the half-depth crossings.
        T_sampled: T of the extreme sample (differs from T0 while the top is unresolved).
    """

    kind: str
    W0: float
    T0: float
    fwhm: float
    Q: float
    efficiency: float
    samples_in_fwhm: int
    W_left: float
    W_right: float
    T_sampled: float = float("nan")

    def to_dict(self) -> dict:
        """Plain dict (for JSON)."""
        return asdict(self)


def find_resonances(W, T, *, prominence: float = 0.05) -> list[Resonance]:
    """Dips and peaks of a sampled T(W) (W need not be uniform).

    Args:
        W: increasing frequencies.
        T: transmission at W.
        prominence: smallest depth/height (in T) that counts as a resonance.

    Returns:
        The resonances sorted by W; peaks only when T is below 1/2 at both ends of the
        window (a raise spectrum, whose background is T = 0: no line drops anything there).
    """
    W, T = np.asarray(W, dtype=float), np.asarray(T, dtype=float)
    if W.ndim != 1 or W.shape != T.shape:
        raise ValueError(f"W and T must be 1D arrays of equal length, got {W.shape}, {T.shape}")
    if len(W) < 3:
        return []
    if np.any(np.diff(W) <= 0):
        raise ValueError("W must be strictly increasing")
    out = []
    # a raise spectrum (a raising filter's drop port) has the background T ~ 0 at the
    # window's ends; where it falls back to 0 between two peaks is no drop line, and
    # "1 - T" there would read as a 100% drop
    kinds = (("dip", -T), ("peak", T)) if max(T[0], T[-1]) >= 0.5 else (("peak", T),)
    for kind, y in kinds:
        pk, props = find_peaks(y, prominence=prominence)
        for p, prom in zip(pk, props["prominences"], strict=True):
            base = y[p] - prom
            # a dip's floor is held at T = 0 (y = -T <= 0); a peak has no such bound
            w0, top = _extremum(W, y, p, base, cap=0.0 if kind == "dip" else np.inf)
            level = base + 0.5 * (top - base)
            wl = _crossing(W, y, p, level, -1)
            wr = _crossing(W, y, p, level, +1)
            fwhm = max(wr - wl, 0.0)
            n_in = int(np.sum((W >= wl) & (W <= wr)))
            t0 = -top if kind == "dip" else top
            eff = 1.0 - t0 if kind == "dip" else t0
            out.append(Resonance(kind, float(w0), float(t0), float(fwhm),
                                 float(w0 / fwhm) if fwhm > 0 else float("inf"), float(eff),
                                 n_in, float(wl), float(wr), float(T[p])))
    return sorted(out, key=lambda r: r.W0)


def _extremum(W, y, p: int, base: float, cap: float = np.inf) -> tuple[float, float]:
    """Position and height of a line's extremum between samples.

    Near a Lorentzian extremum 1/(y - base) is a parabola in W: its vertex through the
    three samples around sample p gives the true top even when no sample hits it. Falls
    back to the sample when that parabola is not sensible (edge, Fano-like asymmetry). The
    top is held at ``cap`` (a dip cannot go below T = 0), which matters when one sample on
    a dip's floor extrapolates far below it.
    """
    if p == 0 or p == len(W) - 1:
        return float(W[p]), float(y[p])
    w = W[p - 1:p + 2]
    h = y[p - 1:p + 2] - base
    if np.any(h <= 0):
        return float(W[p]), float(y[p])
    scale = float(np.max(np.abs(w - W[p])))  # centred and scaled: a line 1e-8 wide at
    x = (w - W[p]) / scale  # W ~ 0.6 is a well-conditioned fit in x, not in W
    c2, c1, c0 = np.polyfit(x, 1.0 / h, 2)
    if c2 <= 0:
        return float(W[p]), float(y[p])
    wv = W[p] + scale * (-c1 / (2 * c2))
    gv = c0 - c1**2 / (4 * c2)
    if not (w[0] < wv < w[2]) or gv <= 0 or base + 1.0 / gv < y[p]:
        return float(W[p]), float(y[p])
    return float(wv), float(min(base + 1.0 / gv, cap))


def _crossing(W, y, p: int, level: float, step: int) -> float:
    """Where y falls to ``level`` walking from sample p in direction ``step``.

    A monotone cubic (PCHIP) through the four samples around the crossing locates it much
    better than linear interpolation on a steep line flank.
    """
    i = p
    while 0 <= i + step < len(W) and y[i + step] > level:
        i += step
    j = i + step
    if not 0 <= j < len(W):  # never falls to the level inside the data: use the end point
        return float(W[i])
    lo, hi = sorted((i, j))
    sl = slice(max(lo - 1, 0), min(hi + 2, len(W)))
    f = PchipInterpolator(W[sl], y[sl] - level)
    fa, fb = float(f(W[lo])), float(f(W[hi]))
    if fa * fb > 0 or fa == fb:
        # the walk started below the level: the vertex between samples stands more than
        # twice as high as sample p (a line narrower than the step); the crossing lies
        # beyond p, and the next sample bounds it
        return float(W[j])
    return float(brentq(f, W[lo], W[hi]))


def refinement_points(W, resonances, *, min_samples: int = 5, max_q: float = 1e6,
                      n_new: int = 8, depth_tol: float = 0.01) -> np.ndarray:
    """New frequencies that resolve every under-sampled resonance.

    Around each resonance with fewer than ``min_samples`` samples in its FWHM, ``n_new``
    points spread over 1.5 FWHM on each side (the FWHM of a barely sampled line is
    overestimated, so repeated calls zoom in); where the interpolated extremum T0 differs
    from the best sample by more than ``depth_tol``, a point at the interpolated W0 (so
    efficiencies are measured, not extrapolated). Resonances narrower than W0/max_q are left
    alone.

    Returns:
        Sorted new frequencies, none closer than 1e-3 FWHM to an existing one.
    """
    W = np.asarray(W, dtype=float)
    new: list[float] = []
    for r in resonances:
        if r.fwhm <= r.W0 / max_q:
            continue
        half = max(r.fwhm, r.W0 / max_q)
        cand = []
        if r.samples_in_fwhm < min_samples:
            cand = list(r.W0 + np.linspace(-1.5, 1.5, n_new) * half)
        if abs(r.T0 - r.T_sampled) > depth_tol:
            cand.append(r.W0)
        tol = 1e-3 * half
        for w in cand:
            if np.min(np.abs(W - w)) > tol and all(abs(w - x) > tol for x in new):
                new.append(float(w))
    return np.array(sorted(new))
