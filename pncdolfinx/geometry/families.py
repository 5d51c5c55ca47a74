"""Layouts of the device families beyond the drop filter (the paper's Figs. 15-17).

Every builder composes the pieces of :mod:`pncdolfinx.geometry.layouts`: lattice blocks
with their own inclusion, solid strips (the W1 guides, horizontal or vertical), pixel
cavities, flux lines with their ports and Sigma regions, PMLs with the lattice continued
into them. Lengths in a. Choices the paper shows only in its figures are parameters, and
``docs/devices.md`` records them.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from pncdolfinx.geometry.design import check_connected
from pncdolfinx.geometry.inclusions import CircularHole, inclusion_of
from pncdolfinx.geometry.layouts import (
    Block,
    CavityCell,
    GeometryError,
    Layout,
    Port,
    Rect,
    Segment,
    cavity_place,
    drop_filter,
    guide_ports,
    line_positions,
    pml_cells,
    strip_width,
    w1_section,
)
from pncdolfinx.params import Hetero, RaisingFilter, TSplitter

__all__ = ["hetero", "raising_filter", "raising_filter_incident", "t_splitter",
           "t_splitter_incident"]


def _dims(cfg, device: str) -> tuple[float, int, int, tuple[int, int, int, int]]:
    """Strip width, columns, rows on each side of a guide, and PML cells of a config."""
    wg = cfg.waveguide
    return (strip_width(wg, device), int(wg.n_cols), int(wg.n_rows), pml_cells(cfg.pml))


def _cavity(name: str, block: Block, i: int, j: int, design, param: str):
    if not (0 <= i < block.nx and 0 <= j < block.ny):
        raise GeometryError(f"{param}: the cavity cell ({i}, {j}) lies outside its lattice block "
                            f"of {block.nx} x {block.ny} cells")
    cell = block.cell(i, j)
    return block.without(i, j), CavityCell(name, cell.x0, cell.y0, design)


def _straight_guide(cfg, **changes) -> Layout:
    """A straight W1 guide with ``cfg``'s lattice, strip and lines (``changes`` replaced).

    The incident-power model of a device whose own reference does not carry the incident
    wave through (a T-splitter, a raising filter with closed guides).
    """
    c = replace(cfg, device="drop_filter", options=None,
                cavity=replace(cfg.cavity, N=2, H=0, column=None, design=None), **changes)
    return drop_filter(c, with_cavity=False)


def _no_overlap(cavities, strips, family: str) -> None:
    for c in cavities:
        for s in strips:
            if c.rect.overlaps(s):
                raise GeometryError(f"{family}: {c.name} overlaps a guide's strip {s}")
    for k, c in enumerate(cavities):
        for d in cavities[k + 1:]:
            if c.rect.overlaps(d.rect):
                raise GeometryError(f"{family}: {c.name} and {d.name} overlap")


# ====================================================================== raising filter
def raising_filter(cfg, *, repair: bool = False) -> Layout:
    """Two parallel W1 guides and one or two cavities between them (Fig. 16).

    The upper guide's strip is centred on y = 0; the middle crystal has ``2 D + 1`` rows
    (one cavity, in its middle row) or ``2 D + spacing + 1`` rows (two cavities, ``D`` rows
    from their guides, ``spacing`` rows apart); the lower strip lies below it. Source and
    Gamma_in are on the upper guide near the left; the ports: ``in``, ``out`` (upper guide,
    right), ``drop`` (lower guide, right: the raised power, the objective) and ``back``
    (lower guide, left, counted towards -x).

    With ``ends = k`` the upper strip stops k cells right of its cavity's column and the
    lower strip starts k cells left of its cavity's column; beyond each end the strip's
    place is taken by a row of holes of radius ``plug_r_over_a`` on its centre line, one a
    cell, which closes the guide (the crystals on both sides keep their rows, so no misfit
    interface forms: shifting a crystal by ``w`` to meet the other would leave one, and at
    W = 0.626 that interface guides the wave away). The ports ``out`` and ``back`` then
    lie in the plugged crystal and are left out.
    """
    opts = cfg.options or RaisingFilter()
    fam = "raising filter"
    w, n_cols, n_rows, (left, right, bottom, top) = _dims(cfg, fam)
    D = int(opts.D)
    n_mid = 2 * D + 1 if opts.cavities == 1 else 2 * D + int(opts.spacing) + 1
    inc = inclusion_of(cfg.lattice)
    nx = left + n_cols + right
    upper = Block(-left, 0.5 * w, nx, n_rows + top, inc)
    middle = Block(-left, -0.5 * w - n_mid, nx, n_mid, inc)
    y_low = middle.y0 - 0.5 * w  # centre of the lower strip
    lower = Block(-left, y_low - 0.5 * w - n_rows - bottom, nx, n_rows + bottom, inc)
    column = n_cols // 2 if cfg.cavity.column is None else int(cfg.cavity.column)
    col_low = column + int(opts.offset) if opts.cavities == 2 else column
    # x where the upper guide stops and the lower one starts (the box's ends: no dead end)
    x_end, x_start = float(n_cols + right), float(-left)
    plugs = []
    if opts.ends is not None:
        x_end, x_start = float(column + 1 + opts.ends), float(col_low - opts.ends)
        if not (0 <= column < n_cols and 0 <= col_low < n_cols):
            raise GeometryError(f"{fam}: Cavity.column = {column} (and the lower cavity's "
                                f"column {col_low}) must lie in [0, {n_cols - 1}]")
        if x_end > n_cols or x_start < 0:
            raise GeometryError(f"{fam}: RaisingFilter.ends = {opts.ends} carries a guide "
                                f"past the crystal's {'right' if x_end > n_cols else 'left'}"
                                f" end (columns 0..{n_cols - 1}, cavity at {column}); choose "
                                f"ends <= {min(n_cols - 1 - column, col_low)}")
        rp = float(opts.plug_r_over_a)
        if rp + inc.outer_radius >= 0.5 * w + 0.5:
            raise GeometryError(f"{fam}: RaisingFilter.plug_r_over_a = {rp} is too large for "
                                f"Waveguide.w = {w}: the plug holes would meet the holes "
                                f"beside the strip (need r_plug + {inc.outer_radius:g} < "
                                f"{0.5 * w + 0.5:g})")
        nu, nl = round(x_end + left), round(x_start + left)
        if nu < nx:
            plugs.append(Block(x_end, -0.5, nx - nu, 1, CircularHole(rp)))
        if nl > 0:
            plugs.append(Block(-left, y_low - 0.5, nl, 1, CircularHole(rp)))
    strips = (Rect(-left, -0.5 * w, x_end, 0.5 * w),
              Rect(x_start, y_low - 0.5 * w, n_cols + right, y_low + 0.5 * w))
    design = check_connected(cfg.cavity.pixels, repair=repair)
    middle, c1 = _cavity("cavity", middle, column + left, n_mid - 1 - D, design, "Cavity.column")
    cavities = [c1]
    if opts.cavities == 2:
        middle, c2 = _cavity("cavity_2", middle, col_low + left, D, design,
                             "RaisingFilter.offset")
        cavities.append(c2)
    _no_overlap(cavities, strips, fam)
    xs, xi, xo = line_positions(cfg.ports, n_cols, fam)
    if opts.ends is not None and not (xi < x_end and xo > x_start):
        raise GeometryError(f"{fam}: with RaisingFilter.ends = {opts.ends} the upper guide ends "
                            f"at x = {x_end:g} and the lower one starts at x = {x_start:g}: "
                            f"Gamma_in (x = {xi:g}) must lie before the first and Gamma_out "
                            f"(x = {xo:g}) after the second")
    lines = [("source", Segment(xs, -0.5 * w, xs, 0.5 * w)),
             ("gamma_in", Segment(xi, -0.5 * w, xi, 0.5 * w)),
             ("gamma_out", Segment(xo, -0.5 * w, xo, 0.5 * w)),
             ("gamma_drop", Segment(xo, y_low - 0.5 * w, xo, y_low + 0.5 * w)),
             ("gamma_back", Segment(xi, y_low - 0.5 * w, xi, y_low + 0.5 * w))]
    L = cfg.ports.sigma_length
    monitors = [("sigma_out", Rect(n_cols - L, -0.5 * w, n_cols, 0.5 * w)),
                ("sigma_drop", Rect(n_cols - L, y_low - 0.5 * w, n_cols, y_low + 0.5 * w))]
    ports = [*guide_ports(),
             Port("drop", "gamma_drop", (1.0, 0.0), region="sigma_drop"),
             Port("back", "gamma_back", (-1.0, 0.0))]
    if opts.ends is not None:  # no guide there: out, back and Sigma_out lie in the crystal
        lines = [ln for ln in lines if ln[0] not in ("gamma_out", "gamma_back")]
        monitors = monitors[1:]
        ports = [p for p in ports if p.name not in ("out", "back")]
    interior = Rect(0.0, lower.y0 + bottom, float(n_cols), upper.y0 + n_rows)
    box = Rect(-left, lower.y0, n_cols + right, upper.y0 + upper.ny)
    return Layout("raising_filter", box, interior, (lower, middle, upper, *plugs), strips,
                  cavities=tuple(cavities), monitors=tuple(monitors), lines=tuple(lines),
                  ports=tuple(ports), objective="drop")


def raising_filter_incident(cfg) -> Layout | None:
    """The incident-power model of a raising filter whose guides end (``ends``).

    A straight W1 guide with the same lattice, strip, source, Gamma_in and length; ``None``
    (the reference, both guides open) when the guides cross the device.
    """
    opts = cfg.options or RaisingFilter()
    return None if opts.ends is None else _straight_guide(cfg)


# ====================================================================== hetero-structure
def hetero(cfg, *, repair: bool = False) -> Layout:
    """Two drop-filter sections in series along one W1 guide (Fig. 15).

    Columns ``[0, split)`` use ``[lattice]`` and hold ``[cavity]`` (``column`` counted from
    the left end, default the section's middle); columns ``[split, n_cols)`` use
    ``[hetero.lattice]`` and hold ``[hetero.cavity]`` (``column`` counted from the
    interface). Both cavities sit ``H`` rows above the strip. With ``incidence = "right"``
    source, ports and Sigma_out are mirrored: the wave enters from the right end and the
    ports count flux towards -x.
    """
    opts = cfg.options or Hetero()
    fam = "hetero-structure"
    w, n_cols, n_rows, (left, right, bottom, top) = _dims(cfg, fam)
    split = n_cols // 2 if opts.split is None else int(opts.split)
    if not 1 <= split <= n_cols - 1:
        raise GeometryError(f"{fam}: Hetero.split = {split} must lie in [1, {n_cols - 1}] "
                            f"(Waveguide.n_cols = {n_cols})")
    blocks, cavities = [], []
    sections = ((cfg.lattice, cfg.cavity, -left, left + split, 0, split, "Cavity"),
                (opts.lattice, opts.cavity, split, n_cols - split + right, split, n_cols - split,
                 "Hetero.cavity"))
    for k, (lat, cav, x0, nx, first, ncols, pname) in enumerate(sections):
        below, above, _ = w1_section(x0, nx, w, n_rows + bottom, n_rows + top,
                                      inclusion_of(lat))
        col, H = cavity_place(cav, n_rows, ncols, fam, pname)  # column within its section
        design = check_connected(cav.pixels, repair=repair)
        above, c = _cavity("cavity" if k == 0 else "cavity_2", above, first + col - x0, H,
                           design, f"{pname}.column")
        blocks += [below, above]
        cavities.append(c)
    strips = (Rect(-left, -0.5 * w, n_cols + right, 0.5 * w),)
    xs, xi, xo = line_positions(cfg.ports, n_cols, fam)
    L = cfg.ports.sigma_length
    if opts.incidence == "right":  # mirror the lines about the middle of the crystal
        xs, xi, xo = n_cols - xs, n_cols - xi, n_cols - xo
        sigma = Rect(0.0, -0.5 * w, L, 0.5 * w)
        normal = (-1.0, 0.0)
    else:
        sigma = Rect(n_cols - L, -0.5 * w, float(n_cols), 0.5 * w)
        normal = (1.0, 0.0)
    lines = tuple((name, Segment(x, -0.5 * w, x, 0.5 * w)) for name, x in
                  (("source", xs), ("gamma_in", xi), ("gamma_out", xo)))
    interior = Rect(0.0, -0.5 * w - n_rows, float(n_cols), 0.5 * w + n_rows)
    box = Rect(-left, -0.5 * w - n_rows - bottom, n_cols + right, 0.5 * w + n_rows + top)
    return Layout("hetero", box, interior, tuple(blocks), strips, cavities=tuple(cavities),
                  monitors=(("sigma_out", sigma),), lines=lines, ports=guide_ports(normal=normal))


# ====================================================================== T-splitter
def _t_geometry(cfg, opts: TSplitter):
    w, _, n_rows, (left, right, bottom, top) = _dims(cfg, "T-splitter")
    xj = int(opts.junction)
    m = math.ceil(0.5 * w + n_rows + max(top, bottom) - 0.5 - 1e-9)
    return w, n_rows, left, right, bottom, top, xj, m


def t_splitter(cfg, *, repair: bool = False) -> Layout:
    """A W1 input guide ending on a perpendicular guide that carries the power up and down.

    The input strip ``|y| <= w/2`` runs from the left PML to x = ``junction``; the vertical
    strip ``junction <= x <= junction + w`` spans the whole height, its ends in the top and
    bottom PMLs. Left of it lie the two half-crystals of the input guide; right of it a
    crystal of ``n_right`` columns whose rows are centred on y = 0, so the device is mirror
    symmetric about the input axis (the branch walls are the two lattices, offset by
    ``(w/2 + 1/2) mod 1`` rows). The optional cavity replaces the cell of that crystal on the
    input axis, ``gap`` cells right of the vertical strip. Ports: ``in`` (+x), ``up``
    (+y, Sigma_up) and ``down`` (-y, Sigma_down), ``port_offset`` inside the top and bottom
    PMLs' edges.
    """
    opts = cfg.options or TSplitter()
    fam = "T-splitter"
    w, n_rows, left, right, bottom, top, xj, m = _t_geometry(cfg, opts)
    if top != bottom:
        raise GeometryError(f"{fam}: PML.top = {top} and PML.bottom = {bottom} must be equal "
                            "(the device is mirror symmetric about the input guide)")
    inc = inclusion_of(cfg.lattice)
    n_right = int(opts.n_right)
    lt = Block(-left, 0.5 * w, left + xj, n_rows + top, inc)
    lb = Block(-left, -0.5 * w - n_rows - bottom, left + xj, n_rows + bottom, inc)
    rb = Block(xj + w, -(m + 0.5), n_right + right, 2 * m + 1, inc)
    box = Rect(-left, -(m + 0.5), xj + w + n_right + right, m + 0.5)
    strips = (Rect(-left, -0.5 * w, xj, 0.5 * w), Rect(xj, box.y0, xj + w, box.y1))
    cavities = ()
    if opts.cavity:
        if not 0 <= opts.gap < n_right:
            raise GeometryError(f"{fam}: TSplitter.gap = {opts.gap} must lie in "
                                f"[0, {n_right - 1}] (TSplitter.n_right = {n_right})")
        design = check_connected(cfg.cavity.pixels, repair=repair)
        rb, c = _cavity("cavity", rb, int(opts.gap), m, design, "TSplitter.gap")
        cavities = (c,)
    p = cfg.ports
    for name in ("source_x", "gamma_in_x"):
        if not 0 < getattr(p, name) < xj:
            raise GeometryError(f"{fam}: Ports.{name} = {getattr(p, name)} must lie on the "
                                f"input arm, 0 < x < TSplitter.junction = {xj}")
    y1 = 0.5 * w + n_rows
    off = opts.port_offset
    if not (off < n_rows and p.sigma_length <= n_rows):
        raise GeometryError(f"{fam}: TSplitter.port_offset = {off} and Ports.sigma_length = "
                            f"{p.sigma_length} must be < Waveguide.n_rows = {n_rows} (the "
                            "branch ports lie on the branches, outside the PML)")
    lines = (("source", Segment(p.source_x, -0.5 * w, p.source_x, 0.5 * w)),
             ("gamma_in", Segment(p.gamma_in_x, -0.5 * w, p.gamma_in_x, 0.5 * w)),
             ("gamma_up", Segment(xj, y1 - off, xj + w, y1 - off)),
             ("gamma_down", Segment(xj, -y1 + off, xj + w, -y1 + off)))
    L = p.sigma_length
    monitors = (("sigma_up", Rect(xj, y1 - L, xj + w, y1)),
                ("sigma_down", Rect(xj, -y1, xj + w, -y1 + L)))
    ports = (Port("in", "gamma_in", (1.0, 0.0), kind="input"),
             Port("up", "gamma_up", (0.0, 1.0), region="sigma_up"),
             Port("down", "gamma_down", (0.0, -1.0), region="sigma_down"))
    interior = Rect(0.0, -y1, xj + w + n_right, y1)
    # mirror symmetric about the input axis: meshed as two mirror halves, so the branches are
    # images node for node (a cavity design without that symmetry is meshed whole)
    symmetric = all(np.array_equal(c.design, c.design[::-1]) for c in cavities)
    return Layout("t_splitter", box, interior, (lb, lt, rb), strips, cavities=cavities,
                  monitors=monitors, lines=lines, ports=ports, objective="up",
                  mirror_y=0.0 if symmetric else None)


def t_splitter_incident(cfg) -> Layout:
    """The incident-power model of a T-splitter: its input arm as a straight W1 guide.

    Same lattice, strip, source and Gamma_in, continued straight through the junction into
    a right-hand PML as long as the left one; its ``in`` port measures the incident power.
    """
    opts = cfg.options or TSplitter()
    _, _, left, _, _bottom, _top, xj, _ = _t_geometry(cfg, opts)
    n_cols = xj + int(opts.n_right) + 1
    ports = replace(cfg.ports, gamma_out_x=min(cfg.ports.gamma_out_x, n_cols - 1
                                               - cfg.ports.gamma_in_x),
                    sigma_length=min(cfg.ports.sigma_length, 1.0))
    return _straight_guide(cfg, waveguide=replace(cfg.waveguide, n_cols=n_cols),
                           pml=replace(cfg.pml, right=left), ports=ports)
