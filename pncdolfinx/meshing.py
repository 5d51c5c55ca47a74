"""Conforming, tagged meshes of device layouts: gmsh OCC on rank 0, then DOLFINx.

A :class:`~pncdolfinx.geometry.layouts.Layout` is turned into a gmsh OpenCASCADE model:
the box is tiled into the crystal region, the PML pieces, the cavity cells and the
monitors; the holes and the vacuum pixels are cut out; the port lines are embedded. Every
face and curve is then classified into a physical group with a stable name (see
:meth:`Layout.cell_group_names` and :meth:`Layout.facet_group_names`). Element sizes follow
the geometry: fine across the narrow ligaments between holes, one pixel in the cavity,
``h_bulk`` elsewhere.

Meshes are cached as ``.msh`` files named by a content hash of the layout and the mesh
resolution, so a device is meshed once. Only rank 0 runs gmsh; the mesh is then
distributed over the communicator.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from pncdolfinx import (
    _stack,  # noqa: F401  (must precede dolfinx)
    jitcache,
)
from pncdolfinx.atomic import write_file, write_json
from pncdolfinx.geometry.layouts import CAVITY_CELL, OUTER_SIDES, Layout, Rect, Segment
from pncdolfinx.params import Resolution

__all__ = [
    "DeviceMesh",
    "MeshingError",
    "build_model",
    "cache_dir",
    "create_mesh",
    "mesh_file",
    "mesh_key",
]

#: Bump when the mesher's output for the same input changes (invalidates the cache).
MESH_FORMAT = 4
FACET_TAG_OFFSET = 100
#: Minimum elements around a hole: keeps the curved (P2) boundary area error below 1e-6.
CIRCLE_ELEMENTS = 64
_TOL = 1e-6  # OCC pads bounding boxes by about 1e-7


class MeshingError(RuntimeError):
    """gmsh could not build or mesh a layout; the message says which and why."""


# ====================================================================== cache
def cache_dir(path: str | os.PathLike | None = None) -> Path:
    """The mesh cache folder: ``path``, else ``$PNC_MESH_CACHE``, else ``./meshes``.

    Raises:
        NotADirectoryError: when that path exists and is not a folder.
    """
    folder = Path(path or os.environ.get("PNC_MESH_CACHE", "meshes"))
    if folder.exists() and not folder.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, "the mesh cache is not a folder", str(folder))
    return folder


def mesh_key(layout: Layout, resolution: Resolution) -> str:
    """Content hash of everything that determines the mesh."""
    import gmsh

    res = asdict(resolution)
    res.pop("degree")  # the FE degree does not change the mesh
    res.pop("max_cells")  # a limit, not a mesh setting
    if res.pop("mirror") and mirror_line_x(layout, resolution) is not None:
        res["mirror"] = True  # (meshes made whole keep the keys they had before it existed)
    blob = json.dumps({"layout": layout.geometry_key(), "resolution": res, "format": MESH_FORMAT,
                       "gmsh": gmsh.__version__}, sort_keys=True, default=float)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


# ====================================================================== gmsh model
def _rect(occ, r) -> int:
    return occ.addRectangle(r.x0, r.y0, 0.0, r.x1 - r.x0, r.y1 - r.y0)


def _bbox(dim: int, tag: int):
    import gmsh

    x0, y0, _, x1, y1, _ = gmsh.model.getBoundingBox(dim, tag)
    return x0, y0, x1, y1


def _inside(bb, rect, tol=_TOL) -> bool:
    x0, y0, x1, y1 = bb
    return (rect.x0 - tol <= x0 and x1 <= rect.x1 + tol
            and rect.y0 - tol <= y0 and y1 <= rect.y1 + tol)


def _size_points(layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Points where ligaments are narrowest: full ligaments and half-gaps.

    Every hole contributes the midpoints of its cell's four edges. Where a neighbouring
    hole exists the point is the centre of a full ligament (width 1 - 2r); where the
    neighbour is a cavity cell or the model's outer boundary the gap is only 1/2 - r.
    """
    centres, radii = layout.holes()
    full, half = [], []
    box = layout.box
    cav = [c.rect for c in layout.cavities]
    for (x, y), r in zip(centres, radii, strict=True):
        for dx, dy in ((0.5, 0.0), (-0.5, 0.0), (0.0, 0.5), (0.0, -0.5)):
            px, py = x + dx, y + dy
            on_box = (abs(px - box.x0) < _TOL or abs(px - box.x1) < _TOL
                      or abs(py - box.y0) < _TOL or abs(py - box.y1) < _TOL)
            periodic = ("x" in layout.periodic and (abs(px - box.x0) < _TOL
                                                    or abs(px - box.x1) < _TOL)) or (
                "y" in layout.periodic and (abs(py - box.y0) < _TOL or abs(py - box.y1) < _TOL))
            at_cavity = any(c.contains(px, py) for c in cav)
            (half if (on_box and not periodic) or at_cavity else full).append((px, py, r))
    return np.unique(np.round(full, 9), axis=0), np.unique(np.round(half, 9), axis=0)


def _threshold(pts: np.ndarray, h_min: float, h_max: float, d_min: float,
               d_max: float) -> int:
    """Size h_min within d_min of the points, growing linearly to h_max at d_max."""
    import gmsh

    field_ = gmsh.model.mesh.field
    dist = field_.add("Distance")
    field_.setNumbers(dist, "PointsList", _add_points(pts))
    thr = field_.add("Threshold")
    field_.setNumber(thr, "InField", dist)
    field_.setNumber(thr, "SizeMin", h_min)
    field_.setNumber(thr, "SizeMax", h_max)
    field_.setNumber(thr, "DistMin", d_min)
    field_.setNumber(thr, "DistMax", d_max)
    return thr


def _size_fields(layout: Layout, res: Resolution, r: float) -> None:
    import gmsh

    field_ = gmsh.model.mesh.field
    lig = 1.0 - 2.0 * r
    neck = math.sqrt(r * lig)  # distance over which a ligament doubles its width
    full, half = _size_points(layout)
    fields = []
    for pts, width in ((full, lig), (half, 0.5 - r)):
        if not len(pts):
            continue
        h = min(res.h_bulk, width / res.ligament_elements)
        fields.append(_threshold(pts, h, res.h_bulk, 0.5 * neck,
                                 0.5 * neck + 4.0 * (res.h_bulk - h) + 1e-3))
    narrow = [p for x, y, inc in layout.inclusions() for p in inc.narrow_places(x, y)]
    for width in sorted({round(p[2], 9) for p in narrow}):  # bridges inside the inclusions
        pts = np.array([p for p in narrow if abs(p[2] - width) < 1e-9])
        h = min(res.h_bulk, width / res.ligament_elements)
        fields.append(_threshold(pts, h, res.h_bulk, 0.5 * width + h,
                                 0.5 * width + h + 4.0 * (res.h_bulk - h) + 1e-3))
    if layout.lines:  # flux lines: stresses on them converge as h^p, so halve h there
        h = 0.5 * res.h_bulk
        pts = np.concatenate([np.linspace([g.x0, g.y0], [g.x1, g.y1],
                                          max(2, int(np.ceil(g.length / (0.5 * h))) + 1))
                              for _, g in layout.lines])
        fields.append(_threshold(pts, h, res.h_bulk, 2.0 * h, 2.0 * h + 4.0 * res.h_bulk))
    for c in layout.cavities:
        box = field_.add("Box")
        rect = c.rect
        field_.setNumber(box, "VIn", res.cavity_size(c.N))
        field_.setNumber(box, "VOut", res.h_bulk)
        for name, value in (("XMin", rect.x0), ("XMax", rect.x1), ("YMin", rect.y0),
                            ("YMax", rect.y1), ("ZMin", -1.0), ("ZMax", 1.0)):
            field_.setNumber(box, name, value)
        field_.setNumber(box, "Thickness", 0.3)
        fields.append(box)
    const = field_.add("MathEval")
    field_.setString(const, "F", repr(float(res.h_bulk)))
    fields.append(const)
    fmin = field_.add("Min")
    field_.setNumbers(fmin, "FieldsList", fields)
    field_.setAsBackgroundMesh(fmin)


def _add_points(pts: np.ndarray) -> list[int]:
    """Free model points for a Distance field (not attached to any curve or surface)."""
    import gmsh

    tags = [gmsh.model.occ.addPoint(x, y, 0.0) for x, y, *_ in pts]
    gmsh.model.occ.synchronize()
    return tags


def _classify_faces(layout: Layout, faces: list[int]) -> dict[str, list[int]]:
    regions = layout.regions()
    groups: dict[str, list[int]] = {name: [] for name in layout.cell_group_names()}
    for f in faces:
        bb = _bbox(2, f)
        for name, rect in regions:
            if _inside(bb, rect):
                groups[name].append(f)
                break
        else:
            raise MeshingError(f"internal: face {f} with bounding box {bb} fits no region")
    return groups


def _box_side(bb, box) -> str | None:
    """Which side of the model box a straight curve with bounding box ``bb`` lies on."""
    if abs(bb[0] - bb[2]) < _TOL:
        for side, x in (("left", box.x0), ("right", box.x1)):
            if abs(bb[0] - x) < _TOL:
                return side
    if abs(bb[1] - bb[3]) < _TOL:
        for side, y in (("bottom", box.y0), ("top", box.y1)):
            if abs(bb[1] - y) < _TOL:
                return side
    return None


def _on_segment(bb, seg) -> bool:
    """A straight curve with bounding box ``bb`` lies on the segment (its bounding box)."""
    sx0, sx1 = sorted((seg.x0, seg.x1))
    sy0, sy1 = sorted((seg.y0, seg.y1))
    return (sx0 - _TOL <= bb[0] and bb[2] <= sx1 + _TOL and sy0 - _TOL <= bb[1]
            and bb[3] <= sy1 + _TOL)


def _classify_curves(layout: Layout, face_group: dict[int, str]) -> dict[str, list[int]]:
    import gmsh

    groups: dict[str, list[int]] = {name: [] for name in layout.facet_group_names()}
    cavity_names = {c.name for c in layout.cavities}
    box = layout.box
    for _, c in gmsh.model.getEntities(1):
        bb = _bbox(1, c)
        up, _ = gmsh.model.getAdjacencies(1, c)
        adjacent = [face_group[f] for f in up if f in face_group]
        for name, seg in layout.lines:
            if _on_segment(bb, seg):
                groups[name].append(c)
        if len(adjacent) == 1:  # a boundary of the solid
            side = _box_side(bb, box)
            if side:
                groups[f"outer_{side}"].append(c)
            elif adjacent[0] in cavity_names or (gmsh.model.getType(1, c) != "Circle" and any(
                    _inside(bb, cav.rect) for cav in layout.cavities)):
                groups["pixels"].append(c)
            else:
                groups["holes"].append(c)
        elif len(adjacent) == 2 and (adjacent[0] in cavity_names) != (
                adjacent[1] in cavity_names):
            groups["cavity_boundary"].append(c)
    return groups


def _set_periodic(layout: Layout) -> None:
    import gmsh

    box = layout.box
    for axis in layout.periodic:
        if axis == "x":
            lo = gmsh.model.getEntitiesInBoundingBox(box.x0 - _TOL, box.y0 - _TOL, -1,
                                                     box.x0 + _TOL, box.y1 + _TOL, 1, dim=1)
            shift = (box.x1 - box.x0, 0.0)
        else:
            lo = gmsh.model.getEntitiesInBoundingBox(box.x0 - _TOL, box.y0 - _TOL, -1,
                                                     box.x1 + _TOL, box.y0 + _TOL, 1, dim=1)
            shift = (0.0, box.y1 - box.y0)
        affine = [1, 0, 0, shift[0], 0, 1, 0, shift[1], 0, 0, 1, 0, 0, 0, 0, 1]
        for _, c in lo:
            x0, y0, x1, y1 = _bbox(1, c)
            hi = gmsh.model.getEntitiesInBoundingBox(
                x0 + shift[0] - _TOL, y0 + shift[1] - _TOL, -1, x1 + shift[0] + _TOL,
                y1 + shift[1] + _TOL, 1, dim=1)
            if len(hi) != 1:
                raise MeshingError(f"periodic {axis}: curve {c} has {len(hi)} partners")
            gmsh.model.mesh.setPeriodic(1, [hi[0][1]], [c], affine)


def _fix_cavity_boundaries(layout: Layout) -> None:
    """Equal segments of length 1/n along every cavity side (n = boundary_segments)."""
    import gmsh

    n = layout.boundary_segments
    for c in layout.cavities:
        r = c.rect
        step = (r.x1 - r.x0) / n
        for _, curve in gmsh.model.getEntities(1):
            x0, y0, x1, y1 = _bbox(1, curve)
            on_side = ((abs(x0 - x1) < _TOL and min(abs(x0 - r.x0), abs(x0 - r.x1)) < _TOL)
                       or (abs(y0 - y1) < _TOL and min(abs(y0 - r.y0), abs(y0 - r.y1)) < _TOL))
            if on_side and _inside((x0, y0, x1, y1), r):
                length = max(x1 - x0, y1 - y0)
                gmsh.model.mesh.setTransfiniteCurve(curve, max(1, round(length / step)) + 1)


def build_model(layout: Layout, resolution: Resolution) -> dict[str, dict[str, int]]:
    """Build and mesh the gmsh model of ``layout`` in the current gmsh session.

    Returns:
        ``{"cells": {name: tag}, "facets": {name: tag}}`` of the physical groups created.
    """
    import gmsh

    occ = gmsh.model.occ
    gmsh.model.add(layout.name)
    tiles = [rect for _, rect in layout.pml_rects()] + [layout.interior]
    tiles += [c.rect for c in layout.cavities] + [rect for _, rect in layout.monitors]
    xm = mirror_line_x(layout, resolution)
    if xm is not None:  # the images of the monitors (Sigma_out's: plain solid), so that the
        known = {_rounded(r) for r in tiles}  # half meshed holds both halves' edges
        tiles += [g for g in (_image_rect(r, xm) for _, r in layout.monitors)
                  if _rounded(g) not in known]
    surfaces = [(2, _rect(occ, r)) for r in tiles]
    if len(surfaces) > 1:
        surfaces, _ = occ.fragment(surfaces[:1], surfaces[1:])
    _centres, radii = layout.holes()
    tools = [t for x, y, inc in layout.inclusions() for t in inc.cut_tools(occ, x, y)]
    for c in layout.cavities:
        tools += [(2, _rect(occ, r)) for r in c.vacuum_rects()]
    if tools:
        surfaces, _ = occ.cut(surfaces, tools)
    if not surfaces:
        raise MeshingError(f"{layout.name}: nothing solid is left after cutting the holes")
    ym = layout.mirror_y
    segments = [seg for _, seg in layout.lines]
    box = layout.box
    if ym is not None:  # mesh the upper half only; its mirror image is the lower half
        half = occ.addRectangle(box.x0, ym, 0.0, box.x1 - box.x0, box.y1 - ym)
        surfaces, _ = occ.intersect(surfaces, [(2, half)])
        segments = [c for c in (_part_beyond(seg, ym, 1) for seg in segments) if c is not None]
    if xm is not None:  # the right half, with the images of the lines (the source's: in
        # no group) so that its mirror image holds the left half's
        half = occ.addRectangle(xm, box.y0, 0.0, box.x1 - xm, box.y1 - box.y0)
        surfaces, _ = occ.intersect(surfaces, [(2, half)])
        images = [Segment(2 * xm - g.x0, g.y0, 2 * xm - g.x1, g.y1) for g in segments]
        segments = list({_rounded(g): g for g in (
            c for c in (_part_beyond(g, xm, 0) for g in segments + images) if c is not None)
        }.values())
    if segments:
        lines = []
        for seg in segments:
            p0 = occ.addPoint(seg.x0, seg.y0, 0.0)
            p1 = occ.addPoint(seg.x1, seg.y1, 0.0)
            lines.append((1, occ.addLine(p0, p1)))
        out, _ = occ.fragment(surfaces, lines)
        surfaces = [dt for dt in out if dt[0] == 2]
    occ.synchronize()
    faces = [t for d, t in gmsh.model.getEntities(2)]
    cell_groups = _classify_faces(layout, faces)
    face_group = {f: name for name, fs in cell_groups.items() for f in fs}
    facet_groups = _classify_curves(layout, face_group)
    for at, axis in ((ym, 1), (xm, 0)):
        if at is not None:  # the half's cut along the mirror line is inside the device
            _drop_boundaries_on_line(facet_groups, at, axis)
    if ym is None and xm is None:  # physical groups before meshing, as always (the .msh
        tags = _add_groups(layout, cell_groups, facet_groups)  # stays byte-identical)
    _set_periodic(layout)
    if layout.boundary_segments:
        _fix_cavity_boundaries(layout)
    r = float(radii.max()) if len(radii) else 0.25
    _size_fields(layout, resolution, r)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", CIRCLE_ELEMENTS)
    gmsh.option.setNumber("Mesh.MeshSizeMax", resolution.h_bulk)
    gmsh.option.setNumber("Mesh.Algorithm", 6)
    gmsh.model.mesh.generate(2)
    if resolution.geometry_order > 1:
        gmsh.model.mesh.setOrder(resolution.geometry_order)
    if ym is not None:
        _mirror_mesh(ym, cell_groups, facet_groups)
        tags = _add_groups(layout, cell_groups, facet_groups)
    if xm is not None:
        _mirror_mesh(xm, cell_groups, facet_groups, axis=0, place=_x_twin_groups(layout, xm))
        tags = _add_groups(layout, cell_groups, facet_groups)
    return tags


def mirror_line_x(layout: Layout, resolution: Resolution) -> float | None:
    """The line x = c the device is meshed about as two mirror halves (``resolution.mirror``).

    The mirror through the cavity (:func:`pncdolfinx.analysis.symmetry.cavity_mirror`).
    None without ``mirror``, and for what has no cavity to mirror (the reference device)
    or is a lone cavity cell (the condensed evaluator's gmsh cavity): those are meshed
    whole. The condensed evaluator's exterior (``boundary_segments`` fixed along the
    cell's sides) is mirrored too, the cell's top and bottom sides split at its centre
    into n/2 segments each, so that the pixel mesh (itself mirror symmetric) still
    conforms node for node. A MeshingError when the device has no such mirror, is meshed
    about a horizontal one (the T-splitter), or has an odd number of boundary segments.
    """
    if not resolution.mirror or not layout.cavities or layout.name == CAVITY_CELL:
        return None
    from pncdolfinx.analysis.symmetry import cavity_mirror

    if layout.mirror_y is not None:
        raise MeshingError(f"{layout.name}: [resolution] mirror meshes a device about the "
                           "vertical line through its cavity; this one is meshed about its "
                           f"horizontal mirror y = {layout.mirror_y}")
    c = cavity_mirror(layout)
    if c is None:
        raise MeshingError(f"{layout.name}: [resolution] mirror = true needs a device that "
                           "is its own mirror image about the vertical line through its "
                           "cavity (box, crystal, guides and the cavity's design)")
    if layout.boundary_segments % 2:
        raise MeshingError(f"{layout.name}: [resolution] mirror = true splits the cavity "
                           f"cell's sides at their middle: its {layout.boundary_segments} "
                           "boundary segments a side must be an even number")
    return c


def _rounded(g) -> tuple:
    return tuple(round(float(v), 9) for v in g.as_tuple())


def _image_rect(r, xm: float) -> Rect:
    return Rect(2 * xm - r.x1, r.y0, 2 * xm - r.x0, r.y1)


def _drop_boundaries_on_line(facet_groups: dict, at: float, axis: int) -> None:
    """Take the curves on the mirror line out of the boundary groups (holes, pixels).

    In the meshed half they bound the solid on one side only, so that they were classified
    as a boundary; once mirrored they are inside the device.
    """
    for name in ("holes", "pixels"):
        if name in facet_groups:
            facet_groups[name] = [c for c in facet_groups[name]
                                  if not _on_line(_bbox(1, c), at, axis)]


def _on_line(bb, at: float, axis: int) -> bool:
    return abs(bb[axis] - at) < _TOL and abs(bb[axis + 2] - at) < _TOL


def _x_twin_groups(layout: Layout, xm: float):
    """Where the mirror image (about x = xm) of a meshed entity belongs: its groups.

    Cells by the image's position among the layout's regions (the image of Sigma_out is
    plain solid, that of its ghost is Sigma_out); curves in the line groups the image
    lies on, with ``outer_left`` and ``outer_right`` swapped and the other boundary groups
    (holes, pixels, cavity boundary) kept.
    """
    regions = layout.regions()
    swap = {"outer_left": "outer_right", "outer_right": "outer_left"}
    lines = {n for n, _ in layout.lines}

    def place(dim: int, entity: int, groups: list[str]) -> list[str]:
        x0, y0, x1, y1 = _bbox(dim, entity)
        bb = (2 * xm - x1, y0, 2 * xm - x0, y1)
        if dim == 2:
            return [next(n for n, rect in regions if _inside(bb, rect))]
        out = [name for name, seg in layout.lines if _on_segment(bb, seg)]
        return out + [swap.get(g, g) for g in groups if g not in lines]

    return place


def _add_groups(layout: Layout, cell_groups, facet_groups) -> dict[str, dict[str, int]]:
    """Physical groups with the layout's stable names and tags."""
    import gmsh

    tags = {"cells": {}, "facets": {}}
    for k, name in enumerate(layout.cell_group_names()):
        tags["cells"][name] = k + 1
        if cell_groups[name]:
            gmsh.model.addPhysicalGroup(2, cell_groups[name], k + 1, name=name)
    for k, name in enumerate(layout.facet_group_names()):
        tags["facets"][name] = FACET_TAG_OFFSET + k + 1
        if facet_groups[name]:
            gmsh.model.addPhysicalGroup(1, facet_groups[name], FACET_TAG_OFFSET + k + 1,
                                        name=name)
    return tags


def _part_beyond(seg, at: float, axis: int):
    """The part of a segment with coordinate ``axis`` (0: x, 1: y) >= at, or None.

    None when that part has no positive length.
    """
    a, b = sorted([(seg.x0, seg.y0), (seg.x1, seg.y1)], key=lambda p: p[axis])
    if b[axis] <= at + _TOL:
        return None
    if a[axis] < at:
        t = (at - a[axis]) / (b[axis] - a[axis])
        a = tuple(at if k == axis else a[k] + (b[k] - a[k]) * t for k in (0, 1))
    return Segment(a[0], a[1], b[0], b[1])


#: Vertex order of a triangle's mirror image with the orientation kept (3 and 6 nodes).
_FLIP = {2: [0, 2, 1], 9: [0, 2, 1, 5, 4, 3]}


def _mirror_mesh(ym: float, cell_groups: dict, facet_groups: dict, *, axis: int = 1,
                 place=None) -> None:
    """Add the mirror image about y = ym (``axis`` 1; x = ym: 0) of the meshed half.

    Every node and element off the mirror line gets a mirrored twin (triangles reordered to
    keep their orientation); nodes on the line are shared. The twins of an entity join the
    groups of the mirrored names (``pml_top`` -> ``pml_bottom``, ...), or those
    ``place(dim, entity, its groups)`` gives, so the whole mesh is exactly symmetric,
    whatever the unstructured mesher did in the half. The twins of all entities that join
    the same groups form one discrete entity.
    """
    import gmsh

    from pncdolfinx.geometry.layouts import mirrored_name

    mesh = gmsh.model.mesh
    free = [(0, t) for _, t in gmsh.model.getEntities(0)
            if not len(gmsh.model.getAdjacencies(0, t)[0])]
    if free:  # the size fields' points: their nodes are in no element, and would leave gaps
        mesh.clear(free)
    on_line, shared = set(), set()
    for dim in (0, 1):
        for _, t in gmsh.model.getEntities(dim):
            if _on_line(_bbox(dim, t), ym, axis):
                on_line.add((dim, t))
                shared.update(mesh.getNodes(dim, t, includeBoundary=True)[0].tolist())
    node_off = int(mesh.getMaxNodeTag())
    elem_off = int(mesh.getMaxElementTag())
    shared_arr = np.array(sorted(shared), dtype=np.int64)

    def new_tags(nodes):
        nodes = np.asarray(nodes, dtype=np.int64)
        return np.where(np.isin(nodes, shared_arr), nodes, nodes + node_off)

    member: dict[tuple[int, int], list[str]] = {}
    for groups, dim in ((cell_groups, 2), (facet_groups, 1)):
        for name, ents in groups.items():
            for e in ents:
                member.setdefault((dim, e), []).append(name)

    def image_groups(dim: int, e: int) -> tuple[str, ...]:
        names = member.get((dim, e), [])
        if place is not None:
            return tuple(place(dim, e, names))
        out = []
        for name in names:
            target = mirrored_name(name)
            if target not in (cell_groups if dim == 2 else facet_groups):
                raise MeshingError(f"mirror meshing: group {name} has no mirror group {target}")
            out.append(target)
        return tuple(out)

    # the images of the entities that join the same groups become one discrete entity:
    # gmsh's addElements and addDiscreteEntity cost time in proportion to the model's size
    # (0.03 s a call on the locally resonant lattice's 12,000 entities), so one call per
    # group, not per entity. The images of curves in no group need no elements (their
    # nodes are the faces' too), nor do those of points.
    buckets: dict[tuple[int, tuple[str, ...]], list[int]] = {}
    tags_new, xyz_new = [], []
    for dim in (0, 1, 2):
        for _, t in gmsh.model.getEntities(dim):
            if (dim, t) in on_line or (dim, t) in free:
                continue  # on the line (shared), or a free point of a size field
            ntags, coords, _ = mesh.getNodes(dim, t, includeBoundary=False)
            ntags = np.asarray(ntags, dtype=np.int64)
            xyz = np.asarray(coords).reshape(-1, 3).copy()
            xyz[:, axis] = 2.0 * ym - xyz[:, axis]
            keep = ~np.isin(ntags, shared_arr)
            tags_new.append(ntags[keep] + node_off)
            xyz_new.append(xyz[keep])
            names = image_groups(dim, t) if dim > 0 else ()
            if dim == 2 or names:
                buckets.setdefault((dim, names), []).append(t)
    holder = None
    for (dim, names), ents in sorted(buckets.items(), key=lambda kv: -kv[0][0]):
        new = gmsh.model.addDiscreteEntity(dim)
        if holder is None:  # every image node on the first image face (a cell group's,
            holder = new    # so that the .msh file keeps it)
            mesh.addNodes(2, holder, np.concatenate(tags_new).tolist(),
                          np.concatenate(xyz_new).ravel().tolist())
        by_type: dict[int, tuple[list, list]] = {}
        for t in ents:
            types, etags, enodes = mesh.getElements(dim, t)
            for et, el, nd in zip(types, etags, enodes, strict=True):
                n = mesh.getElementProperties(et)[3]
                conn = new_tags(nd).reshape(-1, n)
                if et in _FLIP:
                    conn = conn[:, _FLIP[et]]
                elif dim == 2:
                    raise MeshingError(f"mirror meshing: element type {et} is not supported")
                tl, cl = by_type.setdefault(int(et), ([], []))
                tl.append(np.asarray(el, dtype=np.int64) + elem_off)
                cl.append(conn.ravel())
        types = sorted(by_type)
        mesh.addElements(dim, new, types,
                         [np.concatenate(by_type[et][0]).tolist() for et in types],
                         [np.concatenate(by_type[et][1]).tolist() for et in types])
        groups = cell_groups if dim == 2 else facet_groups
        for name in names:
            groups[name] = groups[name] + [new]
    mesh.renumberNodes()  # the shared nodes leave gaps in the tags: DOLFINx wants 1..n
    mesh.renumberElements()


@contextlib.contextmanager
def _gmsh_session(verbose: bool = False):
    import gmsh

    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 1 if verbose else 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        yield gmsh
    finally:
        gmsh.finalize()


def _quality() -> dict[str, float]:
    import gmsh

    _, tags, _ = gmsh.model.mesh.getElements(2)
    tags = np.concatenate(tags) if tags else np.zeros(0, dtype=int)
    out = {"elements": len(tags)}
    if len(tags):
        out["min_sicn"] = float(np.min(gmsh.model.mesh.getElementQualities(tags, "minSICN")))
        out["min_sj"] = float(np.min(gmsh.model.mesh.getElementQualities(tags, "minSJ")))
    return out


def estimated_cells(layout: Layout, resolution: Resolution) -> float:
    """A quick lower estimate of a mesh's triangle count, before gmsh runs.

    Equilateral triangles of side h_bulk fill the box. The refinement at the ligaments adds
    40% (h_bulk = 0.1a, the paper's device) to 240% (h_bulk = 0.15a, a small one): enough
    to refuse an h_bulk that would mesh for hours.
    """
    b = layout.box
    return (b.x1 - b.x0) * (b.y1 - b.y0) / (0.433 * resolution.h_bulk**2)


def mesh_file(layout: Layout, resolution: Resolution, comm, *, cache: str | os.PathLike |
              None = None, verbose: bool = False) -> tuple[Path, dict]:
    """Path of the cached ``.msh`` of ``layout`` (built on rank 0 when missing).

    Returns:
        The path and a dict of meshing statistics (seconds, elements, quality, whether the
        file came from the cache). Every rank gets the same values.

    Raises:
        MeshingError: on every rank, when gmsh fails on rank 0.
    """
    folder = cache_dir(cache)
    path = folder / f"{layout.name}-{mesh_key(layout, resolution)}.msh"
    estimate = estimated_cells(layout, resolution)
    if estimate > resolution.max_cells and not path.exists():
        raise MeshingError(f"{layout.name}: Resolution.h_bulk = {resolution.h_bulk:g} a would "
                           f"make about {estimate:.2g} triangles (limit Resolution.max_cells "
                           f"= {resolution.max_cells:.2g}): raise h_bulk, or raise max_cells "
                           "if the machine can take it")
    info: dict | str | None = None
    if comm.rank == 0:
        try:
            info = _build_file(layout, resolution, path, verbose)
        except MeshingError as e:
            info = str(e)
        except Exception as e:  # gmsh raises bare Exceptions: name the device and the step
            info = f"{layout.name}: gmsh failed to mesh the layout: {e}"
    info = comm.bcast(info, root=0)
    if isinstance(info, str):
        raise MeshingError(info)
    return path, info


def _file_sha256(path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _build_file(layout: Layout, resolution: Resolution, path: Path, verbose: bool) -> dict:
    stats_path = path.with_suffix(".json")
    if path.exists() and stats_path.exists():
        try:
            info = json.loads(stats_path.read_text())
            ok = isinstance(info, dict) and info.get("sha256") == _file_sha256(path)
        except (OSError, ValueError):
            ok = False
        if ok:
            info["cached"] = True
            return info
        import warnings

        warnings.warn(f"mesh cache entry {path} does not match its checksum (corrupt or "
                      "from an older version); meshing it again", stacklevel=2)
    path.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with _gmsh_session(verbose) as gmsh:
        tags = build_model(layout, resolution)
        info = {"seconds": time.perf_counter() - t0, **_quality(),
                "nodes": len(gmsh.model.mesh.getNodes()[0]), "groups": tags}
        if info.get("min_sj", 1.0) <= 0.0:
            raise MeshingError(f"{layout.name}: the mesh has inverted curved elements "
                               f"(min scaled Jacobian {info['min_sj']:.3g}); refine the "
                               "ligaments (Resolution.ligament_elements) or use geometry_order=1")

        def write(tmp):
            gmsh.option.setNumber("Mesh.Binary", 1)
            gmsh.write(tmp)
            info["sha256"] = _file_sha256(tmp)

        write_file(path, write, suffix=".msh")  # a crash never leaves a half-written entry
    write_json(stats_path, info)
    info["cached"] = False
    return info


# ====================================================================== DOLFINx mesh
@dataclass
class DeviceMesh:
    """A distributed DOLFINx mesh with its tags and the names of its physical groups."""

    mesh: object
    cell_tags: object
    facet_tags: object
    cell_groups: dict[str, int]
    facet_groups: dict[str, int]
    layout: Layout
    resolution: Resolution
    path: Path
    info: dict = field(default_factory=dict)

    def cells(self, name: str) -> np.ndarray:
        """Local cell indices of the group ``name``."""
        return self.cell_tags.find(self._tag(self.cell_groups, name))

    def facets(self, name: str) -> np.ndarray:
        """Local facet indices of the group ``name`` (``"outer"``: all four box sides)."""
        if name == "outer":
            return np.unique(np.concatenate([self.facets(f"outer_{s}") for s in OUTER_SIDES]))
        return self.facet_tags.find(self._tag(self.facet_groups, name))

    @staticmethod
    def _tag(groups: dict[str, int], name: str) -> int:
        if name not in groups:
            raise KeyError(f"no physical group {name!r}; known: {', '.join(groups)}")
        return groups[name]

    def measure(self, kind: str = "dx"):
        """``ufl.Measure`` ("dx" or "ds"/"dS") with this mesh's tags as subdomain data."""
        import ufl

        tags = self.cell_tags if kind == "dx" else self.facet_tags
        return ufl.Measure(kind, domain=self.mesh, subdomain_data=tags)

    def areas(self) -> dict[str, float]:
        """Global area of every cell group (assembled; equal on all ranks)."""
        return {name: self._integrate("dx", tag) for name, tag in self.cell_groups.items()}

    def lengths(self) -> dict[str, float]:
        """Global length of every facet group; interior facets counted once."""
        out = {}
        for name, tag in self.facet_groups.items():
            out[name] = self._integrate("ds", tag) + self._integrate("dS", tag)
        return out

    def _integrate(self, kind: str, tag: int) -> float:
        import dolfinx.fem
        import ufl

        one = dolfinx.fem.Constant(self.mesh, dolfinx.default_scalar_type(1.0))
        if kind == "dS":
            form = ufl.avg(one) * self.measure("dS")(tag)
        else:
            form = one * self.measure(kind)(tag)
        local = dolfinx.fem.assemble_scalar(jitcache.form(form))
        return float(np.real(self.mesh.comm.allreduce(local)))

    def summary(self) -> dict:
        """Cells, vertices, areas per group, lengths per line and element quality."""
        tdim = self.mesh.topology.dim
        imap = self.mesh.topology.index_map(tdim)
        vmap = self.mesh.topology.index_map(0)
        return {
            "layout": self.layout.name,
            "cells": int(imap.size_global),
            "vertices": int(vmap.size_global),
            "geometry_order": self.resolution.geometry_order,
            "areas": self.areas(),
            "analytic_areas": self.layout.analytic_areas(),
            "lengths": {k: v for k, v in self.lengths().items()
                        if k in dict(self.layout.lines)},
            "min_quality_sicn": self.info.get("min_sicn"),
            "min_scaled_jacobian": self.info.get("min_sj"),
            "mesh_seconds": self.info.get("seconds"),
            "cached": self.info.get("cached"),
            "msh": str(self.path),
            "layout_key": self.layout.key(),
        }


def create_mesh(layout: Layout, resolution: Resolution | None = None, comm=None, *,
                cache: str | os.PathLike | None = None, verbose: bool = False) -> DeviceMesh:
    """Mesh ``layout`` (or take it from the cache) and distribute it over ``comm``.

    Args:
        layout: the device layout.
        resolution: mesh resolution (default :class:`Resolution`).
        comm: MPI communicator (default ``MPI.COMM_WORLD``).
        cache: mesh cache folder (see :func:`cache_dir`).
        verbose: let gmsh print its progress.

    Returns:
        The :class:`DeviceMesh`.
    """
    import dolfinx.io.gmsh
    from mpi4py import MPI

    comm = comm or MPI.COMM_WORLD
    resolution = resolution or Resolution()
    path, info = mesh_file(layout, resolution, comm, cache=cache, verbose=verbose)
    if comm.rank == 0:
        with _gmsh_session() as gmsh:
            gmsh.merge(str(path))
            data = dolfinx.io.gmsh.model_to_mesh(gmsh.model, comm, 0, gdim=2)
    else:
        data = dolfinx.io.gmsh.model_to_mesh(None, comm, 0, gdim=2)
    groups = info["groups"]
    return DeviceMesh(data.mesh, data.cell_tags, data.facet_tags, groups["cells"],
                      groups["facets"], layout, resolution, path, info)
