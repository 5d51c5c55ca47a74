"""Guided-mode branches of a sampled waveguide dispersion."""

from __future__ import annotations

import numpy as np

__all__ = ["branch_crossings"]


def branch_crossings(kx, modes, guided, parity, w: float, *, max_step: float = 0.06):
    """Wave numbers where a guided branch crosses the frequency ``w``.

    Modes at neighbouring k_x samples are joined into a branch when they have the same
    mirror parity and the nearest frequency, at most ``max_step`` apart; a crossing is
    located by linear interpolation along that piece of branch.

    Args:
        kx: (n_k,) wave numbers.
        modes: (n_k, n_modes) frequencies.
        guided: (n_k, n_modes) mask of the guided modes.
        parity: (n_k, n_modes) mirror overlap (sign = parity).
        w: the frequency.
        max_step: largest frequency jump between samples of one branch.

    Returns:
        List of ``(k_x, parity sign)`` of the crossings.
    """
    kx, modes = np.asarray(kx, dtype=float), np.asarray(modes, dtype=float)
    guided, sign = np.asarray(guided, dtype=bool), np.sign(np.asarray(parity))
    hits = []
    for i in range(len(kx) - 1):
        nxt = np.flatnonzero(guided[i + 1])
        for j in np.flatnonzero(guided[i]):
            same = nxt[sign[i + 1, nxt] == sign[i, j]]
            if not len(same):
                continue
            m = same[np.argmin(np.abs(modes[i + 1, same] - modes[i, j]))]
            a, b = modes[i, j], modes[i + 1, m]
            if abs(a - b) <= max_step and min(a, b) <= w <= max(a, b) and a != b:
                hits.append((float(kx[i] + (w - a) / (b - a) * (kx[i + 1] - kx[i])),
                             int(sign[i, j])))
    return hits
