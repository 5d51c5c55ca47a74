"""Complete band gaps from sampled band structures."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["Gap", "find_gaps", "gaps_violated"]


@dataclass(frozen=True)
class Gap:
    """A complete gap between band ``band`` and ``band + 1`` (0-based, sorted bands).

    Attributes:
        lower: top of band ``band`` (the gap's lower edge).
        upper: bottom of band ``band + 1`` (the upper edge).
        relative: (upper - lower) / midgap frequency.
        band: index of the band below the gap.
    """

    lower: float
    upper: float
    relative: float
    band: int

    def to_dict(self) -> dict:
        """Plain dict (for JSON)."""
        return asdict(self)

    def contains(self, f: float) -> bool:
        """True when frequency ``f`` lies strictly inside the gap."""
        return self.lower < f < self.upper


def find_gaps(frequencies, *, min_relative: float = 1e-3) -> list[Gap]:
    """All complete gaps of a band structure sampled at some k-points.

    Args:
        frequencies: (n_k, n_bands) array; each row is sorted in ascending order inside
            this function, so band ``n`` is the n-th lowest frequency at every k.
        min_relative: smallest relative width reported (filters numerical slivers).

    Returns:
        The gaps, lowest first. No gap is reported above the highest computed band.
    """
    f = np.sort(np.asarray(frequencies, dtype=float), axis=1)
    if f.ndim != 2 or f.shape[0] < 1 or f.shape[1] < 2:
        raise ValueError(f"need an (n_k, n_bands >= 2) array of frequencies, got {f.shape}")
    top = f.max(axis=0)
    bottom = f.min(axis=0)
    gaps = []
    for n in range(f.shape[1] - 1):
        lo, hi = top[n], bottom[n + 1]
        if hi > lo:
            rel = (hi - lo) / (0.5 * (hi + lo))
            if rel >= min_relative:
                gaps.append(Gap(float(lo), float(hi), float(rel), n))
    return gaps


def gaps_violated(gaps: list[Gap], frequencies, *, tol: float = 0.0) -> list[tuple[Gap, float]]:
    """Gaps that extra samples (e.g. from inside the irreducible zone) fall into.

    Args:
        gaps: gaps found on the path.
        frequencies: (n_k, n_bands) frequencies at further k-points.
        tol: ignore intrusions smaller than ``tol`` (relative to the gap width).

    Returns:
        ``(gap, worst intrusion)`` for every gap with a sample strictly inside it.
    """
    f = np.asarray(frequencies, dtype=float).ravel()
    out = []
    for g in gaps:
        inside = f[(f > g.lower) & (f < g.upper)]
        if inside.size:
            depth = float(np.max(np.minimum(inside - g.lower, g.upper - inside)))
            if depth > tol * (g.upper - g.lower):
                out.append((g, depth))
    return out
