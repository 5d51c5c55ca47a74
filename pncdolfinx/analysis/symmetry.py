"""Symmetry of mode fields under the mirrors of the square (point group C4v / D4)."""

from __future__ import annotations

import numpy as np

__all__ = ["MIRRORS", "mirror_overlap", "symmetry_characters"]

#: The three generating mirrors of the square through a centre c: x -> 2c_x - x, y -> 2c_y - y
#: and the diagonal x <-> y. Each maps a point and a vector (u_x, u_y) linearly.
MIRRORS = {
    "mirror_x": (np.array([[-1.0, 0.0], [0.0, 1.0]])),
    "mirror_y": (np.array([[1.0, 0.0], [0.0, -1.0]])),
    "diagonal": (np.array([[0.0, 1.0], [1.0, 0.0]])),
}


def mirror_overlap(u, points, matrix, polarization: str, centre=(0.0, 0.0)) -> float:
    """Overlap <u, g u> / <u, u> of a field with its image under a mirror g.

    For a field of a one-dimensional irreducible representation the overlap is the
    character of g: +1 (even) or -1 (odd).

    Args:
        u: DOLFINx Function (scalar u_z, or in-plane vector).
        points: (n, 2) sample points.
        matrix: 2 x 2 orthogonal matrix of the mirror (about ``centre``).
        polarization: ``"sh"`` (scalars are invariant) or ``"inplane"`` (vectors rotate).
        centre: the mirror's fixed point.
    """
    from pncdolfinx.solvers.sampling import sample

    c = np.asarray(centre, dtype=float)
    pts = np.asarray(points, dtype=float)
    images = (pts - c) @ matrix.T + c
    v, ok = sample(u, pts)
    vg, ok_g = sample(u, images)
    both = ok & ok_g
    if polarization == "inplane":
        vg = vg @ matrix.T  # (g u)(x) = g u(g^-1 x) and g^-1 = g for a mirror
    den = np.sum(np.abs(v[both]) ** 2)
    return float(np.real(np.sum(np.conj(v[both]) * vg[both]) / den)) if den > 0 else 0.0


def symmetry_characters(u, points, polarization: str, centre=(0.0, 0.0)) -> dict[str, float]:
    """Overlaps of a mode with its images under the three mirrors of the square."""
    return {name: mirror_overlap(u, points, m, polarization, centre)
            for name, m in MIRRORS.items()}
