"""Guided-mode branches of a sampled waveguide dispersion."""

from __future__ import annotations

import numpy as np

__all__ = ["branch_crossings"]


def branch_crossings(kx, modes, guided, parity, w: float, *, max_step: float = 0.06,
                     gap: tuple[float, float] | None = None):
    """Wave numbers where a guided branch crosses the frequency ``w``.

    Modes at neighbouring k_x samples are joined into a branch when they have the same
    mirror parity and the nearest frequency, at most ``max_step`` apart; a crossing is
    located by linear interpolation along that piece of branch.

    Both samples must be guided, unless ``w`` lies inside ``gap``, a complete gap of the
    bulk lattice: no bulk band reaches such a frequency, so a branch that passes it is
    guided there even when its sample on one side is still in the bulk bands. That is
    a branch entering the gap steeply between two samples; without ``gap`` it is missed.

    Args:
        kx: (n_k,) wave numbers.
        modes: (n_k, n_modes) frequencies.
        guided: (n_k, n_modes) mask of the guided modes.
        parity: (n_k, n_modes) mirror overlap (sign = parity).
        w: the frequency.
        max_step: largest frequency jump between samples of one branch.
        gap: ``(lower, upper)`` of the complete gap the guided modes lie in, if known.

    Returns:
        List of ``(k_x, parity sign)`` of the crossings.
    """
    kx, modes = np.asarray(kx, dtype=float), np.asarray(modes, dtype=float)
    guided, sign = np.asarray(guided, dtype=bool), np.sign(np.asarray(parity))
    in_gap = gap is not None and gap[0] < w < gap[1]
    finite = np.isfinite(modes)
    hits, seen = [], set()
    for i in range(len(kx) - 1):
        for here, there in ((i, i + 1), (i + 1, i)):  # join from each side's guided modes
            pool = np.flatnonzero(finite[there] if in_gap else guided[there])
            for j in np.flatnonzero(guided[here]):
                same = pool[sign[there, pool] == sign[here, j]]
                if not len(same):
                    continue
                m = same[np.argmin(np.abs(modes[there, same] - modes[here, j]))]
                a_idx, b_idx = (j, m) if here == i else (m, j)
                if (i, a_idx, b_idx) in seen:
                    continue
                seen.add((i, a_idx, b_idx))
                a, b = modes[i, a_idx], modes[i + 1, b_idx]
                if abs(a - b) <= max_step and min(a, b) <= w <= max(a, b) and a != b:
                    hits.append((float(kx[i] + (w - a) / (b - a) * (kx[i + 1] - kx[i])),
                                 int(sign[here, j])))
    return hits
