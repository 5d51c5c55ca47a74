"""Forward and backward Bloch waves from field samples one period apart."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BlochFit", "fit_bloch_waves"]


@dataclass(frozen=True)
class BlochFit:
    """Two counter-propagating Bloch waves u_n = A z^n + B z^-n fitted to samples u_n.

    Attributes:
        z: Bloch multiplier of the wave called forward (|z| = 1 for a propagating mode).
        A, B: amplitudes of the larger (incident) and the smaller (reflected) wave.
        reflection: power reflection |B/A|^2 (equal group speeds in a lossless guide).
        residual: relative least-squares residual of the fit.
    """

    z: complex
    A: complex
    B: complex
    reflection: float
    residual: float

    @property
    def k(self) -> float:
        """Bloch wave number in units of 1/period, in [0, pi]."""
        return float(abs(np.angle(self.z)))


def fit_bloch_waves(samples) -> BlochFit:
    """Fit u_n = A z^n + B z^-n to samples taken at the same point of consecutive cells.

    Both Bloch waves satisfy u_{n+1} + u_{n-1} = (z + 1/z) u_n; ``z + 1/z`` is found by
    least squares, then A and B. Sample at a mirror plane of the cell (x at a hole centre
    or a cell edge), where the forward and backward Bloch functions have equal magnitude.

    Args:
        samples: complex values u_n, at least 4.

    Returns:
        The fit; ``reflection`` is |B/A|^2 with |A| >= |B|.

    Raises:
        ValueError: too few samples, or no propagating wave (|z| far from 1).
    """
    u = np.asarray(samples, dtype=complex).ravel()
    if len(u) < 4:
        raise ValueError(f"need at least 4 samples one period apart, got {len(u)}")
    mid, nb = u[1:-1], u[2:] + u[:-2]
    c = np.vdot(mid, nb) / np.vdot(mid, mid)
    roots = np.roots([1.0, -c, 1.0])
    z = roots[np.argmin(np.abs(np.abs(roots) - 1.0))]
    if abs(abs(z) - 1.0) > 0.05:
        raise ValueError(f"the samples are not a propagating Bloch wave (|z| = {abs(z):.3f}): "
                         "is the frequency inside a gap with no guided mode?")
    n = np.arange(len(u))
    basis = np.column_stack([z**n, z ** (-n)])
    coef, *_ = np.linalg.lstsq(basis, u, rcond=None)
    res = np.linalg.norm(basis @ coef - u) / np.linalg.norm(u)
    a, b = coef if abs(coef[0]) >= abs(coef[1]) else coef[::-1]
    z_fwd = z if abs(coef[0]) >= abs(coef[1]) else 1.0 / z
    return BlochFit(complex(z_fwd), complex(a), complex(b), float(abs(b / a) ** 2), float(res))
