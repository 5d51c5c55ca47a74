"""Symmetry of mode fields under the mirrors of the square (point group C4v / D4)."""

from __future__ import annotations

import numpy as np

__all__ = ["MIRRORS", "PARITY_CLEAR", "cavity_mirror", "cavity_parity", "mirror_overlap",
           "parity_label", "symmetry_characters", "with_parity"]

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
    return _overlap(u, points, matrix, polarization, centre)[0]


def _overlap(u, points, matrix, polarization: str, centre) -> tuple[float, int]:
    """:func:`mirror_overlap` and the number of points it used.

    The overlap is 0 where no point and its image are both in the mesh.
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
    value = float(np.real(np.sum(np.conj(v[both]) * vg[both]) / den)) if den > 0 else 0.0
    return value, int(np.count_nonzero(both))


def symmetry_characters(u, points, polarization: str, centre=(0.0, 0.0)) -> dict[str, float]:
    """Overlaps of a mode with its images under the three mirrors of the square."""
    return {name: mirror_overlap(u, points, m, polarization, centre)
            for name, m in MIRRORS.items()}


#: |parity| at or above which a mode is called even or odd; below it, mixed.
PARITY_CLEAR = 0.8


def cavity_mirror(layout, tol: float = 1e-9) -> float | None:
    """The mirror line x = c through the first cavity's centre, if the device has one.

    The drop filter and the raising filter between open guides are their own image under
    the mirror x -> 2c - x through the cavity (the guide runs across it): the eigenproblem of
    such a device (PML included, no source) splits into modes even and odd under it, and
    a near-degenerate pair of a square-symmetric cavity (the guide splits its E doublet)
    is one of each. None when the layout (box, crystal, inclusions, strips, cavities and
    their designs) is not so symmetric, or has no cavity, or is a periodic cell.
    """
    if not layout.cavities or layout.periodic:
        return None
    c = layout.cavities[0].rect.center[0]

    def r(v):
        return round(float(v) / tol) * tol

    def image(rect) -> tuple:
        return (r(2 * c - rect.x1), r(rect.y0), r(2 * c - rect.x0), r(rect.y1))

    def rounded(rect) -> tuple:
        return (r(rect.x0), r(rect.y0), r(rect.x1), r(rect.y1))

    for rect in (layout.box, layout.interior):
        if image(rect) != rounded(rect):
            return None
    pts = {(r(x), r(y), repr(inc.key())) for x, y, inc in layout.inclusions()}
    if pts != {(r(2 * c - x), y, k) for x, y, k in pts}:
        return None
    strips = {rounded(s) for s in layout.strips}
    if strips != {image(s) for s in layout.strips}:
        return None
    cells = {rounded(cell.rect): cell.design for cell in layout.cavities}
    for cell in layout.cavities:
        twin = cells.get(image(cell.rect))
        if twin is None or twin.shape != cell.design.shape or not np.array_equal(
                twin, cell.design[:, ::-1]):
            return None
    return float(c)


def cavity_parity(u, cell, polarization: str, centre_x: float, design=None) -> float:
    """Overlap of a mode with its image under the mirror x -> 2 centre_x - x, in a cavity.

    Sampled at the centres of the quarter pixels of the cavity cell's solid pixels (two
    per pixel and direction: none on a pixel edge, where a remeshed cavity has its holes'
    boundaries): +1 for an even mode, -1 for an odd one; a value between says the model
    mixes the two (a pair split by less than the mesh's asymmetry).

    Args:
        u: the mode's field (a DOLFINx Function holding the cavity cell).
        cell: the :class:`~pncdolfinx.geometry.layouts.CavityCell`.
        polarization: ``"sh"`` or ``"inplane"``.
        centre_x: the mirror line (:func:`cavity_mirror`).
        design: the cell's 0/1 design (default ``cell.design``), row 0 at the bottom.
    """
    d = np.asarray(cell.design if design is None else design)
    n = d.shape[0]
    rect = cell.rect
    step = (rect.x1 - rect.x0) / (2 * n)
    t = (np.arange(2 * n) + 0.5) * step
    X, Y = np.meshgrid(rect.x0 + t, rect.y0 + t)
    solid = np.kron(d, np.ones((2, 2), dtype=d.dtype)).astype(bool)  # [row (y), col (x)]
    pts = np.column_stack([X[solid], Y[solid]])
    value, used = _overlap(u, pts, MIRRORS["mirror_x"], polarization,
                           (centre_x, rect.center[1]))
    if used == 0:  # (a 0 would read as a mixed pair)
        raise RuntimeError(f"cavity_parity: none of the {len(pts)} points in the solid pixels "
                           f"of {cell.name} {rect} lies in the field's mesh")
    return value


def parity_label(p: float | None) -> str | None:
    """``even``, ``odd`` or ``mixed`` (:data:`PARITY_CLEAR`); None without a parity."""
    if p is None:
        return None
    if p >= PARITY_CLEAR:
        return "even"
    if p <= -PARITY_CLEAR:
        return "odd"
    return "mixed"


def with_parity(modes, layout, polarization: str, *, piece=None) -> list:
    """The modes with their :func:`cavity_parity` (unchanged where the device has no mirror).

    Args:
        modes: :class:`~pncdolfinx.solvers.modes.Mode` list with fields.
        layout: the device's layout (its first cavity is sampled).
        polarization: ``"sh"`` or ``"inplane"``.
        piece: index of the field piece that holds the cavity (the glued model's field
            is ``(exterior, cavity)``); None: the field itself.
    """
    from dataclasses import replace

    c = cavity_mirror(layout)
    if c is None:
        return list(modes)
    cell = layout.cavities[0]
    out = []
    for m in modes:
        if m.u is None:
            out.append(m)
            continue
        u = m.u if piece is None else m.u[piece]
        out.append(replace(m, parity=cavity_parity(u, cell, polarization, c)))
    return out
