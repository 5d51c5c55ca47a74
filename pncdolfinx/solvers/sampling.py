"""Point evaluation of finite-element fields, identical on every rank."""

from __future__ import annotations

from pncdolfinx import _stack  # noqa: F401  (must precede dolfinx)

# isort: split

import dolfinx.geometry
import numpy as np
from mpi4py import MPI

__all__ = ["sample", "sample_on_grid"]


def sample(u, points) -> tuple[np.ndarray, np.ndarray]:
    """Values of ``u`` at ``points``, gathered on all ranks.

    Args:
        u: a :class:`dolfinx.fem.Function` (scalar or vector valued).
        points: (n, 2) or (n, 3) array of coordinates.

    Returns:
        ``(values, found)``: an (n, value_size) complex array (zeros where not found) and a
        boolean mask of the points that lie in the mesh (points in holes are not found).
        Each point is evaluated by the lowest rank that holds it, so the result does not
        depend on the partition.
    """
    mesh = u.function_space.mesh
    comm = mesh.comm
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError(f"points must have shape (n, 2) or (n, 3), got {pts.shape}")
    if pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(len(pts))])
    pts = np.ascontiguousarray(pts)
    tdim = mesh.topology.dim
    tree = dolfinx.geometry.bb_tree(mesh, tdim)
    candidates = dolfinx.geometry.compute_collisions_points(tree, pts)
    colliding = dolfinx.geometry.compute_colliding_cells(mesh, candidates, pts)
    n_local = mesh.topology.index_map(tdim).size_local
    cells = np.full(len(pts), -1, dtype=np.int32)
    for i in range(len(pts)):
        links = colliding.links(i)
        links = links[links < n_local]  # owned cells only: each point has one home
        if len(links):
            cells[i] = links[0]
    mine = np.where(cells >= 0, comm.rank, comm.size).astype(np.int32)
    owner = np.empty_like(mine)
    comm.Allreduce(mine, owner, op=MPI.MIN)
    value_size = int(np.prod(u.function_space.value_shape)) if u.function_space.value_shape \
        else 1
    values = np.zeros((len(pts), value_size), dtype=np.complex128)
    use = np.flatnonzero(owner == comm.rank)
    if len(use):
        values[use] = np.asarray(u.eval(pts[use], cells[use])).reshape(len(use), value_size)
    total = np.zeros_like(values)
    comm.Allreduce(values, total, op=MPI.SUM)
    return total, owner < comm.size


def sample_on_grid(u, rect, *, n: int = 400, aspect: float | None = None) -> dict:
    """Field values on a regular grid over ``rect`` (NaN in holes and vacuum pixels).

    Args:
        u: the field (scalar or vector valued).
        rect: object with x0, y0, x1, y1 (e.g. a layout ``Rect``).
        n: grid points along the longer side.
        aspect: ignored unless given: force ny = n / aspect.

    Returns:
        ``{"x": (nx,), "y": (ny,), "u": (ny, nx, value_size) complex}``, equal on all ranks.
    """
    lx, ly = rect.x1 - rect.x0, rect.y1 - rect.y0
    if aspect is None:
        nx, ny = (n, max(2, round(n * ly / lx))) if lx >= ly else (
            max(2, round(n * lx / ly)), n)
    else:
        nx, ny = n, max(2, round(n / aspect))
    x = np.linspace(rect.x0, rect.x1, nx)
    y = np.linspace(rect.y0, rect.y1, ny)
    X, Y = np.meshgrid(x, y)
    vals, found = sample(u, np.column_stack([X.ravel(), Y.ravel()]))
    vals[~found] = np.nan
    return {"x": x, "y": y, "u": vals.reshape(ny, nx, -1)}
