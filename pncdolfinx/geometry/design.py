"""Square-symmetric pixel designs of the cavity cell.

A design is an N x N array of 0 (vacuum) and 1 (solid), row 0 at the bottom (smallest y),
column 0 at the left. The paper's cavities are invariant under the full symmetry group of
the square (mirrors in x, y and the diagonals, rotations by 90 degrees), so only the 1/8
triangle is free: in the lower-left quadrant (rows and columns ``0 .. N/2 - 1``), the pixels
with ``col <= row``. That is ``(N/2)(N/2 + 1)/2`` genes, read row by row.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from pncdolfinx.params import ParameterError

__all__ = [
    "DesignError",
    "check_connected",
    "checkerboard",
    "decode",
    "encode",
    "gene_count",
    "is_square_symmetric",
    "refine",
    "solid_islands",
    "symmetry_images",
]


class DesignError(ParameterError):
    """A pixel design is malformed or not physically admissible."""


def _check_N(N: int) -> int:
    if not isinstance(N, int | np.integer) or N < 2 or N % 2:
        raise DesignError(f"pixels per side N = {N!r} must be an even integer >= 2")
    return int(N)


def _as_design(design) -> np.ndarray:
    d = np.asarray(design)
    if d.ndim != 2 or d.shape[0] != d.shape[1]:
        raise DesignError(f"a design must be a square N x N array, got shape {d.shape}")
    _check_N(d.shape[0])
    if not np.isin(d, (0, 1)).all():
        raise DesignError("design pixels must be 0 (vacuum) or 1 (solid)")
    return d.astype(np.int8)


def gene_count(N: int) -> int:
    """Number of free pixels (genes) of an N x N square-symmetric design."""
    m = _check_N(N) // 2
    return m * (m + 1) // 2


def _triangle(N: int) -> tuple[np.ndarray, np.ndarray]:
    m = _check_N(N) // 2
    rows, cols = np.tril_indices(m)  # col <= row, row-major order
    return rows, cols


def decode(genes, N: int) -> np.ndarray:
    """Expand the 1/8-triangle genes into the full N x N square-symmetric design.

    Args:
        genes: sequence of ``gene_count(N)`` values in {0, 1}.
        N: pixels per side (even).

    Returns:
        The N x N int8 design.
    """
    g = np.asarray(genes)
    if g.shape != (gene_count(N),):
        raise DesignError(f"N = {N} needs {gene_count(N)} genes, got an array of shape {g.shape}")
    if not np.isin(g, (0, 1)).all():
        raise DesignError("genes must be 0 (vacuum) or 1 (solid)")
    m = N // 2
    rows, cols = _triangle(N)
    q = np.zeros((m, m), dtype=np.int8)
    q[rows, cols] = g
    q[cols, rows] = g  # diagonal mirror
    top = np.concatenate([q, q[:, ::-1]], axis=1)  # mirror in x
    return np.concatenate([top, top[::-1, :]], axis=0)  # mirror in y


def encode(design) -> np.ndarray:
    """The 1/8-triangle genes of a square-symmetric design (inverse of :func:`decode`).

    Raises:
        DesignError: when the design does not have the square's full symmetry.
    """
    d = _as_design(design)
    if not is_square_symmetric(d):
        raise DesignError("design is not invariant under the square's symmetry group")
    rows, cols = _triangle(d.shape[0])
    return d[rows, cols].copy()


def symmetry_images(design) -> list[np.ndarray]:
    """The 8 images of a design under the square's symmetry group (D4)."""
    d = np.asarray(design)
    rots = [np.rot90(d, k) for k in range(4)]
    return rots + [r.T for r in rots]


def is_square_symmetric(design) -> bool:
    """True when all 8 symmetry images of the design are equal to it."""
    d = np.asarray(design)
    return all(np.array_equal(d, img) for img in symmetry_images(d))


def refine(design, factor: int = 2) -> np.ndarray:
    """Map a design to a finer pixel grid, each pixel becoming ``factor x factor`` pixels.

    The paper's two-step optimization maps 30 x 30 to 60 x 60 (factor 2).
    """
    if not isinstance(factor, int | np.integer) or factor < 1:
        raise DesignError(f"refinement factor must be an integer >= 1, got {factor!r}")
    d = _as_design(design)
    return np.kron(d, np.ones((factor, factor), dtype=np.int8))


def checkerboard(N: int, *, corner: int = 1) -> np.ndarray:
    """An N x N checkerboard with pixel (0, 0) equal to ``corner``.

    For even N it is symmetric under the diagonal mirrors and the half turn, not under the
    x and y mirrors: a mesher stress test (pixels touching only at corners), not a GA design.
    """
    _check_N(N)
    i, j = np.indices((N, N))
    return ((i + j + (1 - corner)) % 2 == 0).astype(np.int8)


def solid_islands(design) -> np.ndarray:
    """Boolean mask of solid pixels not connected to the cell boundary.

    Connectivity is through edges or corners (8-neighbourhood), as in the conforming mesh
    where two pixels sharing a corner share a mesh vertex. Solid pixels on the cell's edge
    touch the surrounding crystal, whose cell edges are always solid (r < a/2).
    """
    d = _as_design(design).astype(bool)
    labels, _ = ndimage.label(d, structure=np.ones((3, 3), dtype=int))
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    return d & ~np.isin(labels, border[border > 0])


def check_connected(design, *, repair: bool = False) -> np.ndarray:
    """Check that every solid pixel is connected to the surrounding lattice.

    Args:
        design: N x N 0/1 array.
        repair: remove the disconnected solid islands instead of raising.

    Returns:
        The design (with islands removed when ``repair`` is true).

    Raises:
        DesignError: when islands exist and ``repair`` is false.
    """
    d = _as_design(design)
    islands = solid_islands(d)
    if islands.any():
        if not repair:
            n = ndimage.label(islands, structure=np.ones((3, 3), dtype=int))[1]
            rows, cols = np.nonzero(islands)
            raise DesignError(
                f"cavity design has {n} solid island(s) ({islands.sum()} pixels, e.g. row "
                f"{rows[0]}, column {cols[0]}) not connected to the surrounding lattice: a "
                "floating body has no physical meaning; remove them from the design"
            )
        d = d.copy()
        d[islands] = 0
    return d
