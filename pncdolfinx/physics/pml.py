"""PML coordinate stretching (frequency-scaled, so the forms do not depend on omega)."""

from __future__ import annotations

import ufl

__all__ = ["stretch"]


def _side_depth(x, lo: float, hi: float, t_lo: float, t_hi: float):
    """Normalized depth d/L into the layer below ``lo`` or above ``hi`` (0 in between)."""
    below = (lo - x) / t_lo if t_lo > 0 else 0.0
    above = (x - hi) / t_hi if t_hi > 0 else 0.0
    return ufl.conditional(ufl.lt(x, lo), below, ufl.conditional(ufl.gt(x, hi), above, 0.0))


def stretch(mesh, interior, thickness, *, alpha: float, order: int):
    """Stretch factors ``(s_x, s_y)`` as UFL expressions on ``mesh``.

    s_j = 1 - i alpha (d_j / L_j)^order inside a layer of thickness L_j, where d_j is the
    depth into the layer, and 1 in the physical region. With the e^{+i omega t} convention
    a wave e^{-i k x} with k > 0 (travelling +x) decays in the right-hand layer.

    Args:
        mesh: the DOLFINx mesh.
        interior: the physical region (a ``Rect`` with x0, x1, y0, y1).
        thickness: (left, right, bottom, top) layer thicknesses; 0 means no layer.
        alpha: stretch strength.
        order: polynomial order of the profile.
    """
    x = ufl.SpatialCoordinate(mesh)
    left, right, bottom, top = thickness
    dx = _side_depth(x[0], interior.x0, interior.x1, left, right)
    dy = _side_depth(x[1], interior.y0, interior.y1, bottom, top)
    sx = 1.0 - 1j * alpha * dx**order
    sy = 1.0 - 1j * alpha * dy**order
    return sx, sy
