"""Design clean-up ("abuttal" filter) and the minimum-width constraint of pixel designs.

Conventions (shared with :mod:`pncdolfinx.geometry.design`): a design is an N x N int8
array, 1 = solid, 0 = vacuum. The cavity cell is surrounded by the lattice, whose cell edges
are solid (the holes have r < a/2), so every rule here treats the outside of the cell as
solid: a solid pixel on the cell border always has a solid neighbour, and a 2 x 2 or
e x e block reaching over the border is completed by lattice solid.

The abuttal filter. The paper's pipeline removes the solid pixels that touch nothing but
vacuum along their edges, fills "some isolated voids" and drops floating solid. What counts as
an *isolated* void needs a decision, because the cavity itself is a vacuum region enclosed by
solid: the outside of the cell is solid, so *every* vacuum region is enclosed, and the
vacuum region of the plain lattice cell (the hole) does not even touch the cell border. Hence
"vacuum not connected to the border" would fill the lattice hole and any ring-shaped cavity.
This module uses instead:

* a vacuum pixel whose four edge-neighbours are solid (cell border counting as solid) is
  always filled;
* with ``fill_enclosed=True`` (default) the vacuum is split into 4-connected components and
  every component smaller than the largest one is filled: the largest void (the main
  cavity, together with its symmetric copies, which have the same size) is kept and the
  secondary voids separated from it are filled. Vacuum uses 4-connectivity because solid
  uses 8-connectivity (:func:`~pncdolfinx.geometry.design.solid_islands`): two vacuum pixels
  touching only at a corner are separated by the solid pixels that touch there.

All rules are invariant under the symmetry group of the square, so a square-symmetric input
gives a square-symmetric output.

The minimum width. The minimal solid connection width must satisfy e >= e* (e* = a/30 in the
paper: one pixel at N = 30, two at N = 60). Violations are counted in solid pixels:

* any width: a corner-only hinge, i.e. a 2 x 2 block with exactly two solid pixels on one
  diagonal. Its vacuum analogue (two vacuum pixels on a diagonal, the others solid) is the
  same 2 x 2 pattern, so the rule covers both; its two solid pixels violate.
* e >= 2 pixels: additionally every solid pixel not covered by a fully solid e x e block
  (complement of a morphological opening with an e x e square, the design padded by e
  solid pixels). A one-pixel bar violates at e = 2, a two-pixel bar does not, and a
  one-pixel solid layer lying against the cell border does not (it thickens the lattice).

Only solid is constrained: narrow vacuum slits are allowed.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from pncdolfinx.geometry.design import DesignError, solid_islands
from pncdolfinx.params import ParameterError

__all__ = [
    "E_STAR",
    "abuttal_filter",
    "check_min_width",
    "feasibility_penalty",
    "hinge_pixels",
    "min_width_pixels",
    "min_width_violation",
    "min_width_violations",
    "random_feasible_designs",
]

#: The paper's minimal solid connection width e*, in units of the lattice constant a.
E_STAR = 1.0 / 30.0

_CROSS = ndimage.generate_binary_structure(2, 1)  # 4-connectivity


def _design(design) -> np.ndarray:
    d = np.asarray(design)
    if d.ndim != 2 or d.shape[0] != d.shape[1] or d.shape[0] < 1:
        raise DesignError(f"a design must be a square N x N array, got shape {d.shape}")
    if not np.isin(d, (0, 1)).all():
        raise DesignError("design pixels must be 0 (vacuum) or 1 (solid)")
    return d.astype(np.int8)


def _solid_neighbours(solid: np.ndarray) -> np.ndarray:
    """Number of solid edge-neighbours of each pixel, outside the cell counting as solid."""
    p = np.pad(solid.astype(np.int8), 1, constant_values=1)
    return p[:-2, 1:-1] + p[2:, 1:-1] + p[1:-1, :-2] + p[1:-1, 2:]


def _abuttal_pass(d: np.ndarray, fill_enclosed: bool) -> np.ndarray:
    d = d.copy()
    # 1. solid pixels without a solid edge-neighbour
    solid = d.astype(bool)
    d[solid & (_solid_neighbours(solid) == 0)] = 0
    # 2. voids: single vacuum pixels boxed in by solid, then the secondary voids
    vac = ~d.astype(bool)
    d[vac & (_solid_neighbours(~vac) == 4)] = 1
    if fill_enclosed:
        vac = ~d.astype(bool)
        labels, n = ndimage.label(vac, structure=_CROSS)
        if n > 1:
            sizes = np.bincount(labels.ravel())[1:]
            small = np.flatnonzero(sizes < sizes.max()) + 1
            d[np.isin(labels, small)] = 1
    # 3. floating solid (8-connected islands not reaching the cell border)
    d[solid_islands(d)] = 0
    return d


def abuttal_filter(design, *, fill_enclosed: bool = True, max_passes: int | None = None):
    """Clean a pixel design up to a fixed point of the abuttal rules.

    One pass (1) removes the solid pixels that have no solid edge-neighbour, (2) fills the
    vacuum pixels whose four edge-neighbours are solid and, when ``fill_enclosed``, every
    4-connected vacuum component smaller than the largest one, (3) removes the solid islands
    not connected to the surrounding lattice. Passes repeat until nothing changes, so the
    filter is idempotent. The cell's outside counts as solid (module docstring).

    Args:
        design: N x N array of 0 (vacuum) and 1 (solid).
        fill_enclosed: also fill the secondary voids (all but the largest vacuum region).
        max_passes: safety bound on the number of passes (default N * N + 1; every pass
            that changes the design changes at least one pixel).

    Returns:
        The filtered N x N int8 design (a new array).

    Raises:
        DesignError: for a malformed design.
        RuntimeError: if no fixed point is reached within ``max_passes`` (not observed).
    """
    d = _design(design)
    limit = d.size + 1 if max_passes is None else int(max_passes)
    for _ in range(limit):
        new = _abuttal_pass(d, fill_enclosed)
        if np.array_equal(new, d):
            return new
        d = new
    raise RuntimeError(f"abuttal filter did not reach a fixed point in {limit} passes")


def min_width_pixels(N: int, e_star: float = E_STAR) -> int:
    """Minimal solid width in pixels at N pixels per side: ``max(1, round(N * e_star))``.

    Args:
        N: pixels per side of the cavity cell (>= 1).
        e_star: minimal width in units of the lattice constant (0 < e_star <= 1).
    """
    if not isinstance(N, int | np.integer) or isinstance(N, bool) or N < 1:
        raise ParameterError(f"min_width_pixels: N = {N!r} is invalid: must be an integer >= 1")
    if not (isinstance(e_star, int | float) and 0.0 < e_star <= 1.0):
        raise ParameterError(
            f"min_width_pixels: e_star = {e_star!r} is invalid: must satisfy 0 < e_star <= 1 "
            "(a length in units of the lattice constant)"
        )
    return max(1, round(N * e_star))


def _check_e(e_pixels) -> int:
    if not isinstance(e_pixels, int | np.integer) or isinstance(e_pixels, bool) or e_pixels < 1:
        raise ParameterError(f"e_pixels = {e_pixels!r} is invalid: must be an integer >= 1")
    return int(e_pixels)


def hinge_pixels(design) -> np.ndarray:
    """Boolean mask of the solid pixels in a corner-only hinge (2 x 2 checkerboard block)."""
    s = _design(design).astype(bool)
    a, b, c, e = s[:-1, :-1], s[:-1, 1:], s[1:, :-1], s[1:, 1:]
    main = a & e & ~b & ~c  # solid on the main diagonal of the block
    anti = b & c & ~a & ~e
    mask = np.zeros_like(s)
    mask[:-1, :-1] |= main
    mask[1:, 1:] |= main
    mask[:-1, 1:] |= anti
    mask[1:, :-1] |= anti
    return mask


def min_width_violations(design, e_pixels: int) -> np.ndarray:
    """Boolean mask of the solid pixels violating the minimal width ``e_pixels``.

    Args:
        design: N x N array of 0 (vacuum) and 1 (solid).
        e_pixels: minimal solid width in pixels (see :func:`min_width_pixels`).

    Returns:
        N x N boolean mask; hinges at any width, plus, for ``e_pixels >= 2``, the solid pixels
        not covered by a fully solid ``e_pixels x e_pixels`` block (outside counted solid).
    """
    e = _check_e(e_pixels)
    s = _design(design).astype(bool)
    bad = hinge_pixels(s)
    if e >= 2:
        box = np.ones((e, e), dtype=bool)
        padded = np.pad(s, e, constant_values=True)
        opened = ndimage.binary_opening(padded, structure=box, border_value=1)
        bad |= s & ~opened[e:-e, e:-e]
    return bad


def min_width_violation(design, e_pixels: int) -> int:
    """Number of solid pixels violating the minimal width ``e_pixels`` (0 = feasible)."""
    return int(min_width_violations(design, e_pixels).sum())


def check_min_width(design, e_pixels: int) -> bool:
    """True when the design satisfies the minimal solid width ``e_pixels``."""
    return min_width_violation(design, e_pixels) == 0


def feasibility_penalty(design, e_pixels: int) -> float:
    """Violating pixels divided by N^2: 0 when feasible, at most 1."""
    d = _design(design)
    return min_width_violation(d, e_pixels) / d.size


def random_feasible_designs(N: int, n: int, seed: int = 0, *, e_star: float = E_STAR):
    """``n`` filtered, square-symmetric random designs that pass the minimum-width check.

    Random designs finer than 30 x 30 essentially never pass it (every one-pixel feature
    violates a two-pixel width), so those are refined feasible 30 x 30 designs.
    """
    from pncdolfinx.geometry.design import decode, gene_count, refine

    if N > 30 and N % 30 == 0:
        return [refine(d, N // 30) for d in random_feasible_designs(30, n, seed)]
    rng = np.random.default_rng(seed)
    e = min_width_pixels(N, e_star)
    out = []
    for _ in range(10000 * n):
        d = abuttal_filter(decode(rng.integers(0, 2, gene_count(N)), N), fill_enclosed=False)
        if not min_width_violation(d, e):
            out.append(d)
            if len(out) == n:
                return out
    raise RuntimeError(f"no {n} feasible random {N} x {N} designs found")
