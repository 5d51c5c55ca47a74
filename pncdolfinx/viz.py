"""Pictures: meshes, designs (matplotlib, offscreen). Computes no physics.

matplotlib is imported inside the functions, so ``import pncdolfinx.viz`` stays cheap.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pncdolfinx.geometry.layouts import Layout

__all__ = [
    "field_magnitude",
    "field_norm",
    "plot_adjoint_history",
    "plot_bands",
    "plot_design",
    "plot_field",
    "plot_history",
    "plot_mesh",
    "plot_spectrum",
    "read_msh_triangles",
    "render_field_pyvista",
]

_GROUP_COLOURS = {
    "solid": "#b9c6d6",
    "cavity": "#f2b35e",
    "cavity_2": "#f2b35e",
    "sigma_out": "#8fd18b",
    "sigma_drop": "#8fd18b",
    "sigma_up": "#8fd18b",
    "sigma_down": "#8fd18b",
    "pml_left": "#d9d9d9",
    "pml_right": "#d9d9d9",
    "pml_bottom": "#ebebeb",
    "pml_top": "#ebebeb",
    "pml_corners": "#f5f5f5",
}
_LINE_COLOURS = {"source": "#d62728", "gamma_in": "#1f77b4", "gamma_out": "#9467bd",
                 "gamma_drop": "#2ca02c", "gamma_back": "#17becf", "gamma_up": "#9467bd",
                 "gamma_down": "#2ca02c"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: str | Path, *, title: str = "", dpi: int = 130, **kw) -> Path:
    """Title (optional), tight layout, write the PNG and close the figure."""
    import matplotlib.pyplot as plt

    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=dpi, **kw)
    plt.close(fig)
    return out


def read_msh_triangles(path: str | Path) -> dict[str, np.ndarray]:
    """Vertex triangles of every 2D physical group of a ``.msh`` file.

    Returns:
        ``{group name: (n, 3, 2) array of triangle vertex coordinates}``.
    """
    import gmsh

    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
        tags, coords, _ = gmsh.model.mesh.getNodes()
        xy = np.zeros((int(tags.max()) + 1, 2))
        xy[tags] = coords.reshape(-1, 3)[:, :2]
        out = {}
        for dim, ptag in gmsh.model.getPhysicalGroups(2):
            name = gmsh.model.getPhysicalName(dim, ptag)
            tris = []
            for ent in gmsh.model.getEntitiesForPhysicalGroup(dim, ptag):
                types, _, nodes = gmsh.model.mesh.getElements(2, ent)
                for t, n in zip(types, nodes, strict=True):
                    nn = gmsh.model.mesh.getElementProperties(t)[3]
                    tris.append(n.reshape(-1, nn)[:, :3])
            if tris:
                out[name] = xy[np.concatenate(tris).astype(int)]
        return out
    finally:
        gmsh.finalize()


def _draw_layout_overlay(ax, layout: Layout) -> None:
    import matplotlib.patches as mpatches

    i = layout.interior
    ax.add_patch(mpatches.Rectangle((i.x0, i.y0), i.x1 - i.x0, i.y1 - i.y0, fill=False,
                                    lw=1.0, ls="--", ec="k", label="crystal / PML"))
    for c in layout.cavities:
        r = c.rect
        ax.add_patch(mpatches.Rectangle((r.x0, r.y0), r.x1 - r.x0, r.y1 - r.y0, fill=False,
                                        lw=1.2, ec="#c45500"))
    for name, seg in layout.lines:
        ax.plot([seg.x0, seg.x1], [seg.y0, seg.y1], lw=2.0,
                color=_LINE_COLOURS.get(name, "k"), label=name)


def _mesh_legend_entries(groups, ax):
    """Legend handles of :func:`plot_mesh`: one patch per group colour, then the lines.

    Groups drawn in the same colour (``pml_left`` and ``pml_right``, the Sigma regions,
    ...) share one entry, so the legend stays short.
    """
    from matplotlib.patches import Patch

    by_colour: dict[str, list[str]] = {}
    for name in groups:
        by_colour.setdefault(_GROUP_COLOURS.get(name, "#c7b3e6"), []).append(name)
    handles = [Patch(facecolor=c, edgecolor="#9a9a9a", lw=0.4, label=", ".join(names))
               for c, names in by_colour.items()]
    lines, labels = ax.get_legend_handles_labels()
    return handles + lines, [h.get_label() for h in handles] + labels


def plot_mesh(path: str | Path, layout: Layout, out: str | Path, *, title: str = "") -> Path:
    """Picture of a device mesh: physical groups coloured, ports and cavity outlined.

    Two panels: the whole model, and a zoom on the first cavity (or the model centre) with
    the element edges drawn. The legend sits below both panels.

    Args:
        path: the ``.msh`` file.
        layout: the layout the mesh was built from (for the overlay).
        out: PNG file to write.
        title: figure title.

    Returns:
        The PNG path.
    """
    plt = _pyplot()
    from matplotlib.collections import PolyCollection

    groups = read_msh_triangles(path)
    box = layout.box
    if layout.cavities:
        cx, cy = layout.cavities[0].rect.center
        half = 1.6
    else:
        (cx, cy), half = box.center, 0.6 * max(box.x1 - box.x0, box.y1 - box.y0)
    aspect = min(max((box.x1 - box.x0) / (box.y1 - box.y0), 0.35), 2.5)  # of the first panel
    height = 5.0  # of the panels (inches); 0.7 inch beside each for its tick labels
    fig, axes = plt.subplots(1, 2, figsize=(height * (aspect + 1.0) + 1.4, height + 1.2),
                             gridspec_kw={"width_ratios": [aspect, 1.0]}, layout="constrained")
    for k, ax in enumerate(axes):
        for name, tri in groups.items():
            colour = _GROUP_COLOURS.get(name, "#c7b3e6")
            # the whole model: sub-pixel triangles, filled without antialiasing (no seams,
            # a small PNG); the zoom: element edges drawn
            ax.add_collection(PolyCollection(tri, facecolors=colour,
                                             edgecolors="#4d4d4d" if k == 1 else "none",
                                             linewidths=0.15 if k == 1 else 0.0,
                                             antialiaseds=k == 1, rasterized=True))
        _draw_layout_overlay(ax, layout)
        ax.set_aspect("equal")
        ax.set_xlabel("x / a")
        ax.set_ylabel("y / a")
    axes[0].set_xlim(box.x0, box.x1)
    axes[0].set_ylim(box.y0, box.y1)
    axes[1].set_xlim(cx - half, cx + half)
    axes[1].set_ylim(cy - half, cy + half)
    axes[1].set_title("cavity and its neighbourhood" if layout.cavities else "mesh")
    handles, labels = _mesh_legend_entries(groups, axes[0])
    width = fig.get_figwidth()
    longest = max((len(t) for t in labels), default=1)
    ncol = max(1, min(len(labels), int(width / (0.35 + 0.065 * longest))))
    fig.legend(handles, labels, loc="outside lower center", ncol=ncol, fontsize=8,
               frameon=False, handlelength=1.6, columnspacing=1.2)
    rows = -(-len(labels) // ncol)
    fig.set_figheight(height + 1.0 + 0.17 * rows)  # title, x labels, legend: no empty bands
    n_tri = sum(len(t) for t in groups.values())
    fig.suptitle(title or f"{layout.name}: {n_tri} triangles")
    out = Path(out)
    fig.savefig(out, dpi=110, bbox_inches="tight", pad_inches=0.08)
    plt.close(fig)
    return out


def plot_design(design, out: str | Path, *, title: str = "") -> Path:
    """Pixel picture of a cavity design (solid dark, vacuum white, row 0 at the bottom)."""
    plt = _pyplot()
    d = np.asarray(design)
    fig, ax = plt.subplots(figsize=(4, 4))
    ax.imshow(d, cmap="Greys", origin="lower", vmin=0, vmax=1, interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title or f"{d.shape[0]} x {d.shape[1]} design, {int(d.sum())} solid pixels")
    return _save(fig, out, dpi=120)


def plot_bands(data: dict, out: str | Path, *, title: str = "") -> Path:
    """Band diagram in the style of the paper's Fig. 2, from a ``bands.json`` dict.

    One row per polarization: the unit-cell bands along the k path with the complete gaps
    shaded, and (when computed) the waveguide dispersion: projected bulk bands in grey,
    guided modes coloured by their mirror parity about the strip (solid: symmetric, dashed:
    antisymmetric), target frequencies marked by hollow circles on the guided branches.

    Args:
        data: the dict written by :meth:`pncdolfinx.bands.BandStudy.save`.
        out: PNG file to write.
        title: figure title.

    Returns:
        The PNG path.
    """
    plt = _pyplot()
    pols = list(data["unit_cell"])
    fig, axes = plt.subplots(len(pols), 2, figsize=(11, 4.6 * len(pols)), squeeze=False,
                             gridspec_kw={"width_ratios": [1.6, 1.0]})
    names = {"sh": "out-of-plane (SH)", "inplane": "in-plane (P-SV)"}
    for row, pol in zip(axes, pols, strict=True):
        cell = data["unit_cell"][pol]
        x, W = np.asarray(cell["x"]), np.asarray(cell["W"])
        ax = row[0]
        for g in cell["gaps"]:
            ax.axhspan(g["lower"], g["upper"], color="#ffd27f", alpha=0.5, lw=0)
            ax.text(x[-1] * 0.98, 0.5 * (g["lower"] + g["upper"]),
                    f"{g['lower']:.3f}-{g['upper']:.3f}\n({100 * g['relative']:.1f}%)",
                    ha="right", va="center", fontsize=8)
        ax.plot(x, W, color="k", lw=1.2)
        ax.set_xticks(x[np.asarray(cell["ticks"])],
                      [lb.replace("G", "Γ") for lb in cell["labels"]])
        ax.set_xlim(x[0], x[-1])
        ax.set_ylim(0, float(np.nanmax(W)) * 1.02)
        ax.set_ylabel("W = f a / c_t" if data.get("W_definition") == "fa/ct" else "W")
        ax.set_title(f"unit cell, {names.get(pol, pol)}, r/a = {data['r_over_a']:.4g}")
        ax.grid(alpha=0.3)
        ax = row[1]
        guide = data.get("waveguide", {}).get(pol)
        if guide is None:
            ax.set_visible(False)
            continue
        kx = np.asarray(guide["kx"]) / np.pi
        proj = np.asarray(guide["projected"])
        for b in range(proj.shape[1]):
            ax.fill_between(kx, proj[:, b, 0], proj[:, b, 1], color="0.75", lw=0)
        modes = np.asarray(guide["modes"], dtype=float)
        guided = np.asarray(guide["guided"], dtype=bool)
        parity = np.asarray(guide["parity"])
        sym = guided & (parity > 0)
        anti = guided & (parity <= 0)
        ax.plot(np.broadcast_to(kx[:, None], modes.shape)[sym], modes[sym], "o", ms=3.5,
                color="#1f77b4", label="guided, symmetric")
        ax.plot(np.broadcast_to(kx[:, None], modes.shape)[anti], modes[anti], "s", ms=3.5,
                mfc="none", color="#d62728", label="guided, antisymmetric")
        gap = guide.get("gap")
        if gap:
            ax.set_ylim(gap["lower"] - 0.15 * (gap["upper"] - gap["lower"]),
                        gap["upper"] + 0.15 * (gap["upper"] - gap["lower"]))
        for w, hits in guide.get("target_crossings", {}).items():
            ax.axhline(float(w), color="#2ca02c", lw=0.8, ls=":")
            k_hit = np.array([h[0] for h in hits]) / np.pi
            ax.plot(k_hit, np.full(len(k_hit), float(w)), "o", ms=9, mfc="none", mec="#2ca02c",
                    mew=1.5)
        ax.set_xlim(0, 1)
        ax.set_xlabel("k_x a / π")
        ax.set_title("W1 waveguide: guided modes\n(projected bulk bands grey)", fontsize=10)
        ax.legend(fontsize=7, loc="lower right")
    return _save(fig, out, title=title)


def resonance_rows(data: dict) -> list[str]:
    """One table row per resonance of a saved spectrum: number, W0, Q and efficiency.

    A line flagged ``!`` has Q estimates that disagree; an extremum that owns no pole (the
    maximum of T between two close dips) is named so, with no Q or efficiency of its own.
    """
    agreement = [e.get("agreement", {}) for e in data.get("q_estimates", [])]
    rows = []
    for k, r in enumerate(data.get("resonances", []), start=1):
        ag = agreement[k - 1] if k <= len(agreement) else {}
        if ag.get("trust") == "none":
            rows.append(f"{k}  {r['W0']:.7f}  T {r['T0']:.3f}  between lines (no pole)")
            continue
        kind = "drop" if r["kind"] == "dip" else "raise"
        rows.append(f"{k}  {r['W0']:.7f}  Q {r['Q']:.4g}  {kind} {100 * r['efficiency']:.1f}%"
                    + (" !" if ag.get("flag") else ""))
    return rows


def plot_spectrum(data: dict, out: str | Path, *, title: str = "") -> Path:
    """Transmission spectrum in the style of the paper's Fig. 3, from ``spectrum.json``.

    T(W) (solid), the paper's ratio Phi_out/Phi_in (dashed) and the reflection R (dotted,
    when saved), every resonance marked and
    annotated with W0, Q and its drop/raising efficiency; a zoom panel on the sharpest one.
    """
    plt = _pyplot()
    W, T, ratio = (np.asarray(data[k], dtype=float) for k in ("W", "T", "ratio"))
    res = data.get("resonances", [])
    intensity = data.get("cavity_intensity")
    ncol = 1 + bool(res) + (intensity is not None)
    fig, axes = plt.subplots(1, ncol, figsize=(6 * ncol, 4.5), squeeze=False)
    ax = axes[0, 0]
    if np.isfinite(T).any():
        ax.plot(W, T, "-", color="k", lw=1.2, label="T = Φout / Φout(reference)")
    ax.plot(W, ratio, "--", color="#1f77b4", lw=1.0, label="Φout / Φin")
    if data.get("R") is not None:
        R = np.asarray(data["R"], dtype=float)
        ax.plot(W, R, ":", color="#2ca02c", lw=1.0, label="R = 1 − Φin / Φin(reference)")
    ax.plot(W, T if np.isfinite(T).any() else ratio, ".", color="k", ms=3)
    # numbered markers and one table: close resonances never pile their labels up
    rows = resonance_rows(data)
    for k, r in enumerate(res, start=1):
        ax.plot(r["W0"], r["T0"], "v" if r["kind"] == "dip" else "^", color="#d62728", ms=6)
        ax.annotate(str(k), (r["W0"], r["T0"]), textcoords="offset points", xytext=(0, 7),
                    fontsize=8, ha="center", color="#d62728")
    unresolved = [p for p in data.get("poles", []) if not p.get("resolved", True)]
    for p in unresolved:
        ax.axvline(p["W0"], color="#ff7f0e", ls=":", lw=1.0)
        rows.append(f"?  {p['W0']:.7f}  Q {p['Q']:.4g}  unresolved pole")
    for k, m in enumerate(data.get("modes", []), start=1):
        if m.get("resolved", True):
            rows.append(f"m{k} {m['W0']:.7f}  Q {m['Q']:.4g}  cavity mode (pole)")
        else:
            ax.axvline(m["W0"], color="#9467bd", ls=":", lw=1.0)
            rows.append(f"?  {m['W0']:.7f}  Q {m['Q']:.4g}  unresolved cavity mode")
    if rows:
        ax.text(0.99, 0.02, "\n".join(rows), transform=ax.transAxes, ha="right", va="bottom",
                multialignment="left",
                fontsize=7, family="monospace",
                bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "#999999"})
    ax.set_xlabel("W = f a / c_t")
    ax.set_ylabel("normalized transmission")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title(f"{data.get('polarization', '')} transmission")
    if res:
        r = min(res, key=lambda x: x["fwhm"] if x["fwhm"] > 0 else np.inf)
        half = 4 * max(r["fwhm"], 1e-12)
        sel = (W > r["W0"] - half) & (W < r["W0"] + half)
        ax2 = axes[0, 1]
        curve = T if np.isfinite(T).any() else ratio
        ax2.plot((W[sel] - r["W0"]) / r["W0"] * 1e6, curve[sel], "o-", ms=3, color="k")
        ax2.axvspan((r["W_left"] - r["W0"]) / r["W0"] * 1e6,
                    (r["W_right"] - r["W0"]) / r["W0"] * 1e6, color="#ffd27f", alpha=0.5,
                    label=f"FWHM, {r['samples_in_fwhm']} samples")
        ax2.set_xlabel(f"(W - W0) / W0 × 1e6, W0 = {r['W0']:.7f}")
        ax2.set_title(f"sharpest resonance: Q = {r['Q']:.4g}")
        ax2.grid(alpha=0.3)
        ax2.legend(fontsize=8)
    if intensity is not None:
        ax3 = axes[0, -1]
        inten = np.asarray(intensity, dtype=float)
        ax3.semilogy(W, inten / np.nanmax(inten), ".-", color="#d62728", ms=3)
        qs = [e["intensity"] for e in data.get("q_estimates", []) if "intensity" in e]
        ax3.set_title("cavity intensity" + (f": Q = {qs[0]['Q']:.4g}" if qs else ""))
        ax3.set_xlabel("W = f a / c_t")
        ax3.set_ylabel("∫cavity |u|² (normalized)")
        ax3.grid(alpha=0.3, which="both")
    return _save(fig, out, title=title)


def field_magnitude(u: np.ndarray) -> np.ndarray:
    """|u_z| (SH) or |u| = sqrt(|u_x|^2 + |u_y|^2) (in-plane) of gridded complex values."""
    return np.sqrt(np.sum(np.abs(u) ** 2, axis=-1))


FIELD_SCALES = ("log", "clip", "linear")


def field_norm(mag: np.ndarray, scale: str = "log", decades: float = 3.0,
               max_decades: float = 6.0):
    """Colour normalization of |u|: ``log``, ``clip`` or ``linear``.

    ``log`` spans at least ``decades`` below the maximum, deeper (up to ``max_decades``)
    when the field's bright tenth lies lower: its floor is 3% of the 90th percentile of
    |u|, so that the guide (the brightest tenth of the device besides the cavity) sits
    a decade and more above black. A cavity of Q 3e5-7e5 (Figs. 3b, 9b) is 1e3-1e4 times
    brighter than its guide, which a fixed three decades left at the floor. ``clip`` is
    linear up to the 95th percentile of the nonzero values (brighter values saturate);
    ``linear`` runs from 0 to the maximum, where the guide beside a resonant cavity is black.
    """
    import matplotlib.colors as mcolors

    if scale not in FIELD_SCALES:
        raise ValueError(f"scale = {scale!r}: choose from {', '.join(FIELD_SCALES)}")
    good = mag[np.isfinite(mag) & (mag > 0)]
    vmax = float(good.max()) if good.size else 1.0
    if scale == "log":
        bright = 0.03 * float(np.percentile(good, 90)) if good.size else vmax
        vmin = min(vmax * 10.0**-decades, max(bright, vmax * 10.0**-max_decades))
        return mcolors.LogNorm(vmin=vmin, vmax=vmax, clip=True)
    if scale == "clip":
        return mcolors.Normalize(vmin=0.0, vmax=float(np.percentile(good, 95)) if good.size
                                 else 1.0, clip=True)
    return mcolors.Normalize(vmin=0.0, vmax=vmax)


def plot_field(data: dict, out: str | Path, *, title: str = "", zoom=None,
               outlines=(), scale: str = "log") -> Path:
    """Amplitude picture of a field sampled on a grid (holes and vacuum white).

    Args:
        data: ``{"x", "y", "u"}`` as written by ``sample_on_grid`` (an NPZ loads as such).
        out: PNG path.
        title: figure title.
        zoom: optional (x0, y0, x1, y1) of a second panel (e.g. the cavity).
        outlines: rectangles (x0, y0, x1, y1) drawn on top (cavity cell, PML boundary).
        scale: colour scale of |u| (:func:`field_norm`): ``"log"`` (default: three decades
            or more, so the guide shows beside a bright cavity), ``"clip"`` or ``"linear"``.
    """
    plt = _pyplot()
    import matplotlib.patches as mpatches

    x, y = np.asarray(data["x"]), np.asarray(data["y"])
    mag = field_magnitude(np.asarray(data["u"]))
    panels = [None] if zoom is None else [None, zoom]
    aspect = (x[-1] - x[0]) / (y[-1] - y[0])
    fig, axes = plt.subplots(1, len(panels), squeeze=False,
                             figsize=(5.5 * min(aspect, 2.5) + (5 if zoom else 0), 5.2),
                             gridspec_kw={"width_ratios": [min(aspect, 2.5)]
                                          + ([1.0] if zoom else [])})
    norm = field_norm(mag, scale)
    for ax, box in zip(axes[0], panels, strict=True):
        xs, ys, m = x, y, mag
        if box is not None and "u_zoom" in data:  # a finer grid of the zoom, when saved
            xs, ys = np.asarray(data["x_zoom"]), np.asarray(data["y_zoom"])
            m = field_magnitude(np.asarray(data["u_zoom"]))
        im = ax.imshow(np.ma.masked_invalid(m), origin="lower",
                       extent=(xs[0], xs[-1], ys[0], ys[-1]), cmap="inferno", norm=norm,
                       interpolation="nearest")
        for r in outlines:
            ax.add_patch(mpatches.Rectangle((r[0], r[1]), r[2] - r[0], r[3] - r[1],
                                            fill=False, ec="#5fd3ff", lw=0.8, ls="--"))
        if box is not None:
            ax.set_xlim(box[0], box[2])
            ax.set_ylim(box[1], box[3])
            ax.set_title("zoom")
        ax.set_xlabel("x / a")
        ax.set_ylabel("y / a")
        ax.set_facecolor("white")
    fig.colorbar(im, ax=axes[0, -1], shrink=0.8,
                 label="|u| (normalized)" + ("" if scale == "linear" else f", {scale} scale"))
    return _save(fig, out, title=title)


def render_field_pyvista(u, out: str | Path, *, box=None, scale: str = "log",
                         title: str = "|u|") -> Path | None:
    """Offscreen pyvista rendering of a field on its own finite-element mesh(es).

    Draws |u| (SH: |u_z|; in-plane: sqrt(|u_x|^2 + |u_y|^2)) on the Lagrange cells of the
    field's space, holes left empty. ``u`` is a function or a tuple of functions on meshes
    that tile the device (the exterior and cavity pieces of a glued field): all pieces are
    drawn, on one colour scale. Serial only (returns None on more than one rank: the
    gridded ``plot_field`` picture covers the parallel case).

    Args:
        u: the field, or its pieces.
        out: PNG path.
        box: (x0, y0, x1, y1) to crop to (e.g. the device without its PML); default all.
        scale: ``"log"`` (three decades below the maximum or more, default), ``"clip"`` or
            ``"linear"``, as :func:`field_norm`.
        title: the scalar bar's title.
    """
    pieces = tuple(u) if isinstance(u, tuple | list) else (u,)
    if pieces[0].function_space.mesh.comm.size > 1:
        return None
    import dolfinx.plot
    import pyvista

    try:  # VTK complains about the missing X display before falling back to offscreen
        import vtk

        vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.VERBOSITY_OFF)
    except (ImportError, AttributeError):
        pass
    pyvista.OFF_SCREEN = True
    grids = []
    for piece in pieces:
        cells, types, x = dolfinx.plot.vtk_mesh(piece.function_space)
        grid = pyvista.UnstructuredGrid(cells, types, x)
        vals = np.asarray(piece.x.array).reshape(len(x), -1)
        grid.point_data[title] = np.sqrt(np.sum(np.abs(vals) ** 2, axis=1))
        if box is not None:
            grid = grid.clip_box((box[0], box[2], box[1], box[3], -1.0, 1.0), invert=False)
        if grid.n_points:
            grids.append(grid)
    mag = np.concatenate([g.point_data[title] for g in grids])
    norm = field_norm(mag, scale)
    x0, x1, y0, y1 = (box[0], box[2], box[1], box[3]) if box is not None else (
        min(g.bounds[0] for g in grids), max(g.bounds[1] for g in grids),
        min(g.bounds[2] for g in grids), max(g.bounds[3] for g in grids))
    width = 1200
    height = int(width * (y1 - y0) / (x1 - x0)) + 160  # room for the scalar bar
    plotter = pyvista.Plotter(off_screen=True, window_size=(width, height))
    bar = {"title": title + ("" if scale == "linear" else f" ({scale} scale)"),
           "position_x": 0.25, "position_y": 0.02, "width": 0.5, "height": 0.06}
    for i, grid in enumerate(grids):
        plotter.add_mesh(grid, scalars=title, cmap="inferno", show_edges=False,
                         clim=(norm.vmin, norm.vmax), log_scale=scale == "log",
                         show_scalar_bar=i == 0, scalar_bar_args=bar)
    plotter.set_background("white")
    plotter.view_xy()
    plotter.camera.parallel_projection = True
    # the device fills the window down to the scalar bar's strip, edge to edge
    half = 0.5 * (y1 - y0) * plotter.window_size[1] / (plotter.window_size[1] - 160)
    plotter.camera.focal_point = ((x0 + x1) / 2, y1 - half, 0.0)
    plotter.camera.position = ((x0 + x1) / 2, y1 - half, 10.0)
    plotter.camera.parallel_scale = half
    out = Path(out)
    plotter.screenshot(str(out))
    plotter.close()
    return out


def plot_adjoint_history(history: list[dict], out: str | Path, *, title: str = "") -> Path:
    """Adjoint run: objective J and grayness per iteration, continuation steps marked.

    The binary designs scored along the way (``J_binary``) are drawn as dots, and the
    polish rounds that follow the density run (``stage = "polish"``) as a shaded span.
    """
    plt = _pyplot()
    it = np.array([h["iteration"] for h in history])
    J = np.array([h["J"] for h in history])
    gray = np.array([h["grayness"] for h in history])
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True,
                                  gridspec_kw={"height_ratios": [2, 1]})
    ax.semilogy(it, np.maximum(J, 1e-12), "-", color="k", lw=1.0, label="J")
    binary = [(h["iteration"], h["J_binary"]) for h in history if "J_binary" in h]
    if binary:
        bi, bJ = np.array(binary).T
        ax.semilogy(bi, np.maximum(bJ, 1e-12), ".", color="#ff7f0e", ms=3,
                    label="binary design")
    for h in history:
        if h.get("stage") == "result":
            ax.semilogy([h["iteration"]], [max(h["J"], 1e-12)], "*", color="#2ca02c", ms=9,
                        label=f"result {h['J']:.3g}")
    polish = [h["iteration"] for h in history if h.get("stage") in ("polish", "result")]
    if polish:
        for a in (ax, ax2):
            a.axvspan(min(polish) - 0.5, max(polish) + 0.5, color="#2ca02c", alpha=0.12,
                      lw=0, label="polish (orbit flips)" if a is ax else None)

    def step(h):
        return (h.get("stage"), h.get("beta"), h["q_smooth"])

    steps = [(h["iteration"], h) for k, h in enumerate(history)
             if k == 0 or step(h) != step(history[k - 1])]
    for i0, h in steps:
        for a in (ax, ax2):
            a.axvline(i0, color="#1f77b4", lw=0.6, alpha=0.6)
        q = h["q_smooth"]
        if h.get("stage") == "result":
            continue
        head = "polish" if h.get("stage") == "polish" else f"β {h['beta']:g}"
        ax.annotate(f"{head}\n" + (f"Q_s {q:.0e}" if q else "real W"), (i0, 1.0),
                    xycoords=("data", "axes fraction"), fontsize=7, va="top")
    ax.set_ylabel("J = E / E_ref")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="lower left")
    ax2.plot(it, gray, color="#d62728", lw=1.0)
    ax2.set_ylabel("grayness")
    ax2.set_xlabel("iteration")
    ax2.grid(alpha=0.3)
    return _save(fig, out, title=title or "adjoint optimization")


def plot_history(history, out: str | Path, *, title: str = "") -> Path:
    """GA history: best and mean fitness, feasible fraction and evaluations per second.

    ``history`` is a list of generation entries (one stage) or the content of
    ``history.json`` (all stages, joined, with the stage boundaries marked and the
    evaluation rate in a lower panel).
    """
    plt = _pyplot()
    if isinstance(history, dict):
        stages = [*history.get("previous", []), history]
    else:
        stages = [{"N": None, "history": history, "timing": []}]
    g, best, mean, feas, rate_g, rate, bounds = [], [], [], [], [], [], []
    offset = 0
    for st in stages:
        h = st["history"]
        g += [offset + e["generation"] for e in h]
        best += [e["best"] if e["best"] is not None else np.nan for e in h]
        mean += [e["mean"] if e["mean"] is not None else np.nan for e in h]
        feas += [e.get("feasible_fraction") or 0.0 for e in h]
        for t in st.get("timing", []):
            rate_g.append(offset + t["generation"])
            rate.append(t["evaluations_per_second"])
        bounds.append((offset, st.get("N")))
        offset += len(h)
    if rate:
        fig, (ax, axr) = plt.subplots(2, 1, figsize=(7, 6), sharex=True,
                                      gridspec_kw={"height_ratios": [3, 1.2]})
    else:
        fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.semilogy(g, best, "-", color="k", label="best")
    ax.semilogy(g, mean, "--", color="#1f77b4", label="mean")
    ax.set_ylabel("fitness E(W) / E_ref(W)")
    ax.grid(alpha=0.3, which="both")
    for x0, N in bounds:
        if N is not None:
            ax.axvline(x0, color="0.5", lw=0.8)
            ax.text(x0, 1.0, f" {N}x{N}", transform=ax.get_xaxis_transform(), va="bottom",
                    fontsize=8)
    ax2 = ax.twinx()
    ax2.plot(g, feas, ":", color="#2ca02c", label="feasible fraction")
    ax2.set_ylim(0, 1.05)
    ax2.set_ylabel("feasible fraction")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8)
    if rate:
        axr.plot(rate_g, rate, ".", ms=2, color="#d62728")
        axr.set_ylabel("new evaluations / s")
        axr.set_xlabel("generation")
        axr.grid(alpha=0.3)
    else:
        ax.set_xlabel("generation")
    ax.set_title(title or "GA history", pad=14)
    return _save(fig, out, dpi=120)
