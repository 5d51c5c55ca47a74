"""Cavity modes and field pictures: the workflow behind ``pnc mode``.

It also writes the field output of ``pnc spectrum``.
A mode search checks that the target lies in a complete band gap of the lattice (a mode
outside the gaps cannot be confined), solves the complex-frequency eigenproblem of the
device or of the cavity in the bulk crystal (:mod:`pncdolfinx.solvers.modes`), labels the
modes by their symmetry about the cavity centre and saves the best one: ``mode.json``,
the field on a grid (``mode_field.npz``, re-plotted by ``pnc plot``), a picture and an XDMF
file for ParaView.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pncdolfinx.geometry.devices import device_layout
from pncdolfinx.params import Bands, DeviceConfig, ModeSearch, ParameterError

__all__ = ["ModeResult", "check_in_gap", "find_modes", "gap_warning", "lattice_gaps",
           "save_field"]


def lattice_gaps(cfg: DeviceConfig, polarization: str, *, comm=None, cache=None) -> list:
    """The complete band gaps of the unit cell of ``cfg``'s lattice (a coarse band scan)."""
    from mpi4py import MPI

    from pncdolfinx.bands import _problem, unit_cell_bands
    from pncdolfinx.geometry.layouts import unit_cell
    from pncdolfinx.meshing import create_mesh

    dm = create_mesh(unit_cell(cfg.lattice), cfg.resolution, comm or MPI.COMM_WORLD,
                     cache=cache)
    prob = _problem(dm, polarization, cfg.material.lam_hat, cfg.resolution.degree)
    cell = unit_cell_bands(prob, Bands(polarizations=(polarization,), n_per_segment=8,
                                       n_bands=8, supercell=False))
    return cell.gaps


def _gap_of(gaps, cfg: DeviceConfig, polarization: str, W: float):
    for g in gaps:
        if g.contains(W):
            return g
    listed = ", ".join(f"{g.lower:.4f}-{g.upper:.4f}" for g in gaps) or "none"
    raise ParameterError(f"target W = {W} lies outside the complete {polarization} band gaps "
                         f"of the lattice (r/a = {cfg.lattice.r_over_a}: {listed}); no cavity "
                         "mode can be confined there")


def check_in_gap(cfg: DeviceConfig, polarization: str, W: float, *, comm=None, cache=None):
    """Raise a clear error when W lies outside every complete gap of the lattice.

    Returns:
        The gap that contains W.
    """
    return _gap_of(lattice_gaps(cfg, polarization, comm=comm, cache=cache), cfg,
                   polarization, W)


def gap_warning(cfg: DeviceConfig, polarization: str, W_lo: float, W_hi: float, *,
                comm=None, cache=None) -> str | None:
    """A warning when [W_lo, W_hi] is not inside one complete gap of the lattice, else None.

    Outside the gaps the guide is not confined by the crystal: transmission, drop
    efficiency and Q computed there mean little (T may exceed 1, the PML sees bulk waves).
    """
    gaps = lattice_gaps(cfg, polarization, comm=comm, cache=cache)
    try:
        _gap_of(gaps, cfg, polarization, W_lo)
        g = _gap_of(gaps, cfg, polarization, W_hi)
    except ParameterError as e:
        return f"warning: {e}"
    if not g.contains(W_lo):
        return (f"warning: W = {W_lo} ... {W_hi} spans more than one {polarization} band gap "
                "of the lattice (bulk bands in between)")
    return None


def _edge_points(rect, n: int = 31) -> np.ndarray:
    """Sample points on a grid over the central part of a rectangle."""
    x = np.linspace(rect.x0, rect.x1, n)
    y = np.linspace(rect.y0, rect.y1, n)
    return np.array([(a, b) for a in x for b in y])


@dataclass
class ModeResult:
    """The modes found near a target, the best (cavity) mode first."""

    search: ModeSearch
    modes: list
    characters: dict
    model_layout: object

    def to_dict(self) -> dict:
        """JSON-ready dict (the layout of ``mode.json``)."""
        return {"polarization": self.search.polarization, "W_target": self.search.W_target,
                "model": self.search.model, "modes": [m.to_dict() for m in self.modes],
                "best": self.modes[0].to_dict(), "symmetry_characters": self.characters}


def find_modes(cfg: DeviceConfig, search: ModeSearch, *, comm=None, cache=None,
               min_fraction: float = 0.01) -> ModeResult:
    """Resonant cavity modes near ``search.W_target``.

    Raises:
        ParameterError: the target lies outside the band gaps.
        ModeNotFoundError: no mode with at least ``min_fraction`` of its energy in the
            cavity near the target.
    """
    from mpi4py import MPI

    from pncdolfinx.analysis.symmetry import symmetry_characters
    from pncdolfinx.geometry.layouts import point_defect
    from pncdolfinx.solvers.modes import ModeNotFoundError, complex_modes
    from pncdolfinx.spectrum import harmonic_problem

    comm = comm or MPI.COMM_WORLD
    check_in_gap(cfg, search.polarization, search.W_target, comm=comm, cache=cache)
    if search.model == "crystal":
        layout = point_defect(cfg.lattice, cfg.cavity, n_cells=search.n_cells,
                              pml=search.pml_cells)
    else:
        layout = device_layout(cfg)
    hp = harmonic_problem(cfg, layout, search.polarization, comm=comm, cache=cache)
    window = 0.02
    modes = complex_modes(hp, search.W_target, nev=search.nev, window=window)
    near = [m for m in modes if abs(m.W.real - search.W_target) <= window * search.W_target]
    if not layout.cavities or not near or near[0].fraction < min_fraction:
        hint = ", ".join(f"W = {m.W.real:.5f} ({100 * m.fraction:.2g}% in the cavity)"
                         for m in modes[:3])
        raise ModeNotFoundError(
            f"no cavity mode near W = {search.W_target} (within {100 * window:g}% holding at "
            f"least {100 * min_fraction:g}% of its energy in the cavity); nearest modes: "
            f"{hint}")
    cav = layout.cavities[0].rect
    centre = cav.center
    box = type(cav)(cav.x0 - 1.0, cav.y0 - 1.0, cav.x1 + 1.0, cav.y1 + 1.0)
    chars = symmetry_characters(modes[0].u, _edge_points(box) if search.model == "crystal"
                                else _edge_points(cav), search.polarization, centre)
    return ModeResult(search, modes, chars, layout)


def save_field(u, layout, folder: str | Path, stem: str, *, comm, title: str = "",
               n: int = 500) -> Path:
    """Field on a grid (NPZ), its picture with a cavity zoom (PNG) and an XDMF file.

    ``u`` is a function, or a tuple of functions on meshes that tile the device (the
    exterior and cavity pieces of a glued field,
    :class:`pncdolfinx.optimize.condensed.GluedDevice`): each grid point takes the value of
    the first piece that holds it, and every piece gets its own XDMF file (``<stem>.xdmf``,
    ``<stem>_1.xdmf``, ...). Serial runs also render the field (all its pieces) on its
    finite-element meshes with pyvista (``<stem>_fe.png``), cropped to the device inside
    its PML. Both pictures use a log scale of |u|.
    """
    import dolfinx.io

    folder = Path(folder)
    pieces = tuple(u) if isinstance(u, tuple | list) else (u,)
    grid = _sample_pieces(pieces, layout.box, n)
    outlines = [layout.interior.as_tuple()] + [c.rect.as_tuple() for c in layout.cavities]
    zoom = None
    extra = {}
    if layout.cavities:
        c = layout.cavities[0].rect
        zoom = (c.x0 - 1.5, c.y0 - 1.5, c.x1 + 1.5, c.y1 + 1.5)
        fine = _sample_pieces(pieces, type(c)(*zoom), 300)
        extra = {"x_zoom": fine["x"], "y_zoom": fine["y"], "u_zoom": fine["u"]}
        grid.update(extra)
    if comm.rank == 0:
        np.savez_compressed(folder / f"{stem}.npz", x=grid["x"], y=grid["y"], u=grid["u"],
                            outlines=np.array(outlines),
                            zoom=np.array(zoom if zoom else [], dtype=float),
                            title=np.array(title), **extra)
        from pncdolfinx.viz import plot_field

        plot_field(grid, folder / f"{stem}.png", title=title, zoom=zoom, outlines=outlines)
    for i, piece in enumerate(pieces):
        name = f"{stem}.xdmf" if i == 0 else f"{stem}_{i}.xdmf"
        with dolfinx.io.XDMFFile(piece.function_space.mesh.comm, str(folder / name), "w") as f:
            f.write_mesh(piece.function_space.mesh)
            f.write_function(_on_geometry_degree(piece))
    from pncdolfinx.viz import render_field_pyvista

    # serial: the FE field itself, every piece, cropped to the device without its absorbers
    render_field_pyvista(pieces, folder / f"{stem}_fe.png", box=layout.interior.as_tuple())
    return folder / f"{stem}.png"


def _on_geometry_degree(u):
    """``u`` itself, or its interpolant in the Lagrange space of its mesh's geometry degree.

    XDMF stores a field at the mesh's nodes only: a P3 (or P1) field on a quadratic mesh is
    written as its P2 interpolant (the NPZ grid and the pictures sample ``u`` itself).
    """
    import dolfinx.fem

    mesh = u.function_space.mesh
    degree = mesh.geometry.cmaps[0].degree
    element = u.function_space.ufl_element()
    if element.embedded_superdegree == degree:
        return u
    V = dolfinx.fem.functionspace(mesh, ("Lagrange", degree, element.reference_value_shape))
    w = dolfinx.fem.Function(V, name=u.name)
    w.interpolate(u)
    return w


def _sample_pieces(pieces, rect, n: int) -> dict:
    """Grid samples of a field given in pieces: the first piece holding a point wins."""
    from pncdolfinx.solvers.sampling import sample_on_grid

    grid = sample_on_grid(pieces[0], rect, n=n)
    for piece in pieces[1:]:
        other = sample_on_grid(piece, rect, n=n)
        missing = ~np.isfinite(grid["u"]) & np.isfinite(other["u"])
        grid["u"] = np.where(missing, other["u"], grid["u"])
    return grid


def write_mode_result(result: ModeResult, folder: str | Path, *, comm) -> None:
    """``mode.json`` and the best mode's field files."""
    folder = Path(folder)
    if comm.rank == 0:
        (folder / "mode.json").write_text(json.dumps(result.to_dict(), indent=1))
    best = result.modes[0]
    save_field(best.u, result.model_layout, folder, "mode_field", comm=comm,
               title=f"{result.search.polarization} cavity mode W = {best.W.real:.7f}, "
                     f"Q = {best.Q:.4g}")
