"""Device layouts: pure-Python descriptions of what the mesher builds.

All lengths are in units of the lattice constant a. A :class:`Layout` is made of

- ``box``: the outer rectangle (crystal plus absorbing layers) and ``interior``, the crystal
  region without the PML;
- ``blocks``: rectangles filled with an aligned square lattice of holes (the lattice of a
  block starts at its lower-left corner; cells can be removed to host a cavity);
- ``strips``: solid rectangles without holes (waveguide cores), for pictures and checks;
- ``cavities``: N x N pixel cells replacing a lattice cell;
- ``monitors``: named areas (Sigma_out) and ``lines``: named segments (source, Gamma_in,
  Gamma_out);
- ``periodic``: the axes along which a cell is periodic (unit cells, supercells);
- ``boundary_segments``: when > 0, the sides of every cavity cell are meshed with exactly
  this many equal segments, so a separately meshed cavity conforms to the rest of the
  device (the condensed evaluator glues the two along that boundary).

Devices are functions that compose these pieces; the mesher knows only the pieces, so a new
device is a new layout function, never a new mesher.

Coordinates of the drop filter (Fig. 1 of the paper): the strip is centred on y = 0,
``|y| <= w/2``; the crystal spans ``0 <= x <= n_cols``; the PMLs lie outside it, with the
lattice (and the strip) continued into them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from pncdolfinx.geometry.design import check_connected
from pncdolfinx.geometry.inclusions import CircularHole, Inclusion, inclusion_from_key, inclusion_of
from pncdolfinx.params import Cavity, DeviceConfig, Lattice, Ports, Waveguide
from pncdolfinx.validation import ParameterError

__all__ = [
    "CAVITY_CELL",
    "Block",
    "CavityCell",
    "GeometryError",
    "Layout",
    "Port",
    "Rect",
    "Segment",
    "cavity_cell_alone",
    "cavity_place",
    "drop_filter",
    "guide_ports",
    "homogeneous_strip",
    "layout_from_key",
    "line_positions",
    "mirrored_name",
    "pml_cells",
    "point_defect",
    "strip_width",
    "unit_cell",
    "w1_section",
    "waveguide_supercell",
]

_TOL = 1e-9
#: Sides of the model box; their facets are the groups ``outer_<side>``.
OUTER_SIDES = ("left", "right", "bottom", "top")


class GeometryError(ParameterError):
    """A layout is geometrically impossible (overlaps, parts outside the model, ...)."""


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle [x0, x1] x [y0, y1]."""

    x0: float
    y0: float
    x1: float
    y1: float

    def __post_init__(self):
        if not (self.x1 > self.x0 and self.y1 > self.y0):
            raise GeometryError(f"empty rectangle {self}")

    @property
    def area(self) -> float:
        """Area of the rectangle."""
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    @property
    def center(self) -> tuple[float, float]:
        """Centre point."""
        return 0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1)

    def contains(self, x: float, y: float, tol: float = _TOL) -> bool:
        """True when (x, y) lies in the closed rectangle (with tolerance)."""
        return self.x0 - tol <= x <= self.x1 + tol and self.y0 - tol <= y <= self.y1 + tol

    def contains_rect(self, other: Rect, tol: float = _TOL) -> bool:
        """True when ``other`` lies inside this rectangle."""
        return self.contains(other.x0, other.y0, tol) and self.contains(other.x1, other.y1, tol)

    def overlaps(self, other: Rect, tol: float = _TOL) -> bool:
        """True when the interiors of the two rectangles intersect."""
        return (min(self.x1, other.x1) - max(self.x0, other.x0) > tol
                and min(self.y1, other.y1) - max(self.y0, other.y0) > tol)

    def as_tuple(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1)."""
        return (self.x0, self.y0, self.x1, self.y1)


@dataclass(frozen=True)
class Segment:
    """Straight line segment from (x0, y0) to (x1, y1)."""

    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def length(self) -> float:
        """Length of the segment."""
        return math.hypot(self.x1 - self.x0, self.y1 - self.y0)

    def as_tuple(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1)."""
        return (self.x0, self.y0, self.x1, self.y1)


@dataclass(frozen=True)
class Block:
    """A rectangle filled with a square lattice of inclusions (circular holes by default).

    Cell (i, j) spans [x0 + i, x0 + i + 1] x [y0 + j, y0 + j + 1] and holds an inclusion at
    its centre unless (i, j) is in ``removed``. ``inclusion`` may be given as a radius
    (a :class:`~pncdolfinx.geometry.inclusions.CircularHole`).
    """

    x0: float
    y0: float
    nx: int
    ny: int
    inclusion: Inclusion | float
    removed: frozenset[tuple[int, int]] = frozenset()

    def __post_init__(self):
        if not isinstance(self.inclusion, Inclusion):
            object.__setattr__(self, "inclusion", CircularHole(float(self.inclusion)))

    @property
    def radius(self) -> float:
        """Radius of the disc that holds each inclusion's vacuum."""
        return self.inclusion.outer_radius

    @property
    def rect(self) -> Rect:
        """The block's rectangle."""
        return Rect(self.x0, self.y0, self.x0 + self.nx, self.y0 + self.ny)

    def cell(self, i: int, j: int) -> Rect:
        """Rectangle of cell (i, j)."""
        if not (0 <= i < self.nx and 0 <= j < self.ny):
            raise GeometryError(f"cell ({i}, {j}) is outside a block of {self.nx} x {self.ny}")
        return Rect(self.x0 + i, self.y0 + j, self.x0 + i + 1, self.y0 + j + 1)

    def hole_centres(self) -> np.ndarray:
        """(n, 2) array of the inclusion centres."""
        i, j = np.meshgrid(np.arange(self.nx), np.arange(self.ny), indexing="ij")
        keep = np.ones(i.shape, dtype=bool)
        for ii, jj in self.removed:
            keep[ii, jj] = False
        return np.column_stack([self.x0 + i[keep] + 0.5, self.y0 + j[keep] + 0.5])

    def without(self, i: int, j: int) -> Block:
        """The same block with the inclusion of cell (i, j) removed."""
        self.cell(i, j)
        return replace(self, removed=self.removed | {(i, j)})

    def cell_of(self, rect: Rect) -> tuple[int, int] | None:
        """(i, j) of the cell that ``rect`` is exactly, or ``None``."""
        i, j = rect.x0 - self.x0, rect.y0 - self.y0
        if (abs(i - round(i)) < _TOL and abs(j - round(j)) < _TOL
                and abs(rect.x1 - rect.x0 - 1) < _TOL and abs(rect.y1 - rect.y0 - 1) < _TOL
                and 0 <= round(i) < self.nx and 0 <= round(j) < self.ny):
            return round(i), round(j)
        return None


@dataclass(frozen=True)
class Port:
    """A measurement port: a flux line, its positive direction and an optional Sigma region.

    Args:
        name: the port's name (``in``, ``out``, ``drop``, ``up``, ...).
        line: facet group of its flux line (a segment across a guide).
        normal: unit vector along which flux is counted positive: downstream, so an input
            port counts the power entering the device and an output port the power leaving.
        region: cell group averaged with the same normal (the paper's Sigma_out), if any.
        kind: ``"input"`` or ``"output"``.
    """

    name: str
    line: str
    normal: tuple[float, float]
    region: str | None = None
    kind: str = "output"

    def __post_init__(self):
        n = tuple(float(c) for c in self.normal)
        if len(n) != 2 or abs(math.hypot(*n) - 1.0) > 1e-9:
            raise GeometryError(f"port {self.name}: normal {self.normal} must be a unit vector")
        object.__setattr__(self, "normal", n)
        if self.kind not in ("input", "output"):
            raise GeometryError(f"port {self.name}: kind {self.kind!r} must be input or output")

    def key(self) -> list:
        """JSON-ready description."""
        return [self.name, self.line, list(self.normal), self.region, self.kind]


@dataclass(frozen=True)
class CavityCell:
    """An N x N pixel cell with lower-left corner (x0, y0) and side ``size``."""

    name: str
    x0: float
    y0: float
    design: np.ndarray = field(compare=False, repr=False)
    size: float = 1.0

    @property
    def N(self) -> int:
        """Pixels per side."""
        return int(self.design.shape[0])

    @property
    def rect(self) -> Rect:
        """The cavity cell's rectangle."""
        return Rect(self.x0, self.y0, self.x0 + self.size, self.y0 + self.size)

    @property
    def vacuum_area(self) -> float:
        """Area of the vacuum pixels."""
        return float((self.design == 0).sum()) * (self.size / self.N) ** 2

    def vacuum_rects(self) -> list[Rect]:
        """The vacuum pixels merged into few rectangles (row runs stacked vertically)."""
        h = self.size / self.N
        runs: dict[tuple[int, int], int] = {}  # (start, stop) -> first row of an open stack
        rects = []
        for row in range(self.N + 1):
            current = set()
            if row < self.N:
                line = np.concatenate([[0], (self.design[row] == 0).astype(int), [0]])
                edges = np.flatnonzero(np.diff(line))
                current = {(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)}
            for run in list(runs):
                if run not in current:
                    first = runs.pop(run)
                    rects.append(Rect(self.x0 + run[0] * h, self.y0 + first * h,
                                      self.x0 + run[1] * h, self.y0 + row * h))
            for run in current:
                runs.setdefault(run, row)
        return rects

    def key(self) -> dict:
        """Canonical description (for content hashes)."""
        return {"name": self.name, "x0": self.x0, "y0": self.y0, "size": self.size,
                "design": "".join(map(str, self.design.ravel().tolist())), "N": self.N}


@dataclass(frozen=True)
class Layout:
    """A device as the mesher sees it (see the module docstring)."""

    name: str
    box: Rect
    interior: Rect
    blocks: tuple[Block, ...]
    strips: tuple[Rect, ...] = ()
    cavities: tuple[CavityCell, ...] = ()
    monitors: tuple[tuple[str, Rect], ...] = ()
    lines: tuple[tuple[str, Segment], ...] = ()
    periodic: tuple[str, ...] = ()
    boundary_segments: int = 0
    ports: tuple[Port, ...] = ()
    objective: str = ""
    mirror_y: float | None = None

    def __post_init__(self):
        self.validate()

    # ------------------------------------------------------------------ ports
    def port(self, name: str) -> Port:
        """The port called ``name``."""
        for p in self.ports:
            if p.name == name:
                return p
        raise GeometryError(f"{self.name} has no port {name!r}; ports: "
                            f"{', '.join(p.name for p in self.ports) or 'none'}")

    @property
    def input_port(self) -> Port | None:
        """The first input port (where the guided wave enters), if any."""
        return next((p for p in self.ports if p.kind == "input"), None)

    @property
    def output_port(self) -> Port | None:
        """The objective's output port (``objective``, else the first output)."""
        if self.objective:
            return self.port(self.objective)
        return next((p for p in self.ports if p.kind == "output"), None)

    def reference(self, name: str | None = None) -> Layout:
        """The same device with every design cell restored to a normal lattice cell."""
        blocks = list(self.blocks)
        for c in self.cavities:
            for k, b in enumerate(blocks):
                ij = b.cell_of(c.rect)
                if ij is not None and ij in b.removed:
                    blocks[k] = replace(b, removed=b.removed - {ij})
                    break
            else:
                raise GeometryError(f"{self.name}: {c.name} replaces no cell of a lattice block")
        return replace(self, name=name or f"{self.name}_reference", blocks=tuple(blocks),
                       cavities=(), boundary_segments=0)

    def inclusions(self) -> list[tuple[float, float, Inclusion]]:
        """(x, y, inclusion) of every inclusion over all blocks."""
        return [(float(x), float(y), b.inclusion) for b in self.blocks
                for x, y in b.hole_centres()]

    # ------------------------------------------------------------------ holes
    def holes(self) -> tuple[np.ndarray, np.ndarray]:
        """Hole centres (n, 2) and radii (n,) over all blocks."""
        centres = [b.hole_centres() for b in self.blocks]
        radii = [np.full(len(c), b.radius) for b, c in zip(self.blocks, centres, strict=True)]
        if not centres:
            return np.zeros((0, 2)), np.zeros(0)
        return np.concatenate(centres), np.concatenate(radii)

    # ------------------------------------------------------------------ regions
    @property
    def pml_thickness(self) -> tuple[float, float, float, float]:
        """(left, right, bottom, top) PML thicknesses."""
        b, i = self.box, self.interior
        return (i.x0 - b.x0, b.x1 - i.x1, i.y0 - b.y0, b.y1 - i.y1)

    def pml_rects(self) -> list[tuple[str, Rect]]:
        """The PML pieces: sides and corners (pieces of zero thickness omitted)."""
        b, i = self.box, self.interior
        xs = [(b.x0, i.x0, "left"), (i.x0, i.x1, None), (i.x1, b.x1, "right")]
        ys = [(b.y0, i.y0, "bottom"), (i.y0, i.y1, None), (i.y1, b.y1, "top")]
        out = []
        for x0, x1, sx in xs:
            for y0, y1, sy in ys:
                if (sx is None and sy is None) or x1 - x0 < _TOL or y1 - y0 < _TOL:
                    continue
                name = "pml_corners" if sx and sy else f"pml_{sx or sy}"
                out.append((name, Rect(x0, y0, x1, y1)))
        return out

    def regions(self) -> list[tuple[str, Rect]]:
        """Cell regions in classification order: cavities, monitors, PML, then 'solid'.

        A point belongs to the first region that contains it.
        """
        return ([(c.name, c.rect) for c in self.cavities] + list(self.monitors)
                + self.pml_rects() + [("solid", self.interior)])

    def cell_group_names(self) -> list[str]:
        """Names of the cell groups, in tag order (tag = position + 1)."""
        names: list[str] = []
        for name, _ in self.regions():
            if name not in names:
                names.append(name)
        return names

    def facet_group_names(self) -> list[str]:
        """Names of the facet groups, in tag order (tag = 100 + position + 1)."""
        names = [name for name, _ in self.lines] + ["holes"]
        if self.cavities:
            names += ["pixels", "cavity_boundary"]
        names += [f"outer_{side}" for side in OUTER_SIDES]
        return names

    def region_of(self, x: float, y: float) -> str:
        """Name of the cell region holding point (x, y)."""
        for name, rect in self.regions():
            if rect.contains(x, y):
                return name
        raise GeometryError(f"point ({x}, {y}) lies outside the model box")

    def analytic_areas(self) -> dict[str, float]:
        """Solid area of every cell group: rectangles minus discs minus vacuum pixels."""
        regions = self.regions()
        areas: dict[str, float] = {}
        claimed: list[Rect] = []
        for name, rect in regions:
            own = rect.area - sum(r.area for r in claimed if rect.contains_rect(r))
            areas[name] = areas.get(name, 0.0) + own
            claimed.append(rect)
        for c in self.cavities:
            areas[c.name] -= c.vacuum_area
        tiles = [*self.pml_rects(), ("solid", self.interior)]
        for x, y, inc in self.inclusions():
            r = inc.outer_radius
            disc = Rect(x - r, y - r, x + r, y + r)
            name, home = next((n, rc) for n, rc in regions if rc.contains(x, y))
            if home.contains_rect(disc) or name not in dict(tiles):
                areas[name] -= inc.vacuum_area()
                continue
            for tname, rect in tiles:  # a hole across the PML interface: split exactly
                if rect.overlaps(disc):
                    areas[tname] -= _disc_in_rect(x, y, r, rect)
        return areas

    def line_lengths(self) -> dict[str, float]:
        """Length of every named line."""
        return {name: seg.length for name, seg in self.lines}

    # ------------------------------------------------------------------ checks
    def validate(self) -> None:
        """Check that the pieces fit together; raise :class:`GeometryError` if not."""
        if not self.box.contains_rect(self.interior):
            raise GeometryError(f"{self.name}: crystal region {self.interior} exceeds the box")
        inner = [(c.name, c.rect) for c in self.cavities] + list(self.monitors)
        for k, (name, rect) in enumerate(inner):
            if not self.interior.contains_rect(rect):
                raise GeometryError(f"{self.name}: {name} {rect} is outside the crystal region "
                                    f"{self.interior} (it must not reach into the PML)")
            for other, orect in inner[k + 1:]:
                if rect.overlaps(orect):
                    raise GeometryError(f"{self.name}: {name} overlaps {other}")
        centres, radii = self.holes()
        if len(radii) and radii.max() >= 0.5:
            raise GeometryError(f"{self.name}: hole radius {radii.max()} >= a/2: holes overlap")
        tiles = {rect.as_tuple() for _, rect in self.pml_rects()} | {self.interior.as_tuple()}
        boxes = [rect for _, rect in self.regions()] + list(self.strips)
        for x, y, inc in self.inclusions():
            r = inc.outer_radius
            disc = Rect(x - r, y - r, x + r, y + r)
            if not self.box.contains_rect(disc):
                raise GeometryError(f"{self.name}: hole at ({x:g}, {y:g}) leaves the model box")
            for rect in boxes:
                if rect.as_tuple() in tiles and isinstance(inc, CircularHole):
                    continue  # a circular hole may straddle the PML interface (areas split)
                # a disc must lie inside or outside each region, never across its boundary
                if rect.overlaps(disc) and not rect.contains_rect(disc):
                    raise GeometryError(
                        f"{self.name}: hole at ({x:g}, {y:g}) crosses the boundary of {rect}")
        for c in self.cavities:
            for (x, y), r in zip(centres, radii, strict=True):
                if c.rect.overlaps(Rect(x - r, y - r, x + r, y + r)):
                    raise GeometryError(f"{self.name}: {c.name} overlaps the hole at ({x}, {y})")
        for name, seg in self.lines:
            if seg.length < _TOL:
                raise GeometryError(f"{self.name}: line {name} has zero length")
            if not (self.interior.contains(seg.x0, seg.y0) and
                    self.interior.contains(seg.x1, seg.y1)):
                raise GeometryError(f"{self.name}: line {name} leaves the crystal region")
            pts = np.linspace([seg.x0, seg.y0], [seg.x1, seg.y1], 65)
            if len(radii):
                d = np.linalg.norm(pts[:, None, :] - centres[None, :, :], axis=2) - radii
                if (d < _TOL).any():
                    raise GeometryError(f"{self.name}: line {name} crosses a hole")
            for c in self.cavities:
                if any(c.rect.contains(x, y, -_TOL) for x, y in pts):
                    raise GeometryError(f"{self.name}: line {name} crosses {c.name}")
        for axis in self.periodic:
            if axis not in ("x", "y"):
                raise GeometryError(f"{self.name}: periodic axis {axis!r} must be 'x' or 'y'")
        if self.mirror_y is not None:
            self._check_mirror()
        names = dict(self.lines)
        regions = {n for n, _ in self.monitors}
        for p in self.ports:
            if p.line not in names:
                raise GeometryError(f"{self.name}: port {p.name} names no line {p.line!r}")
            if p.region is not None and p.region not in regions:
                raise GeometryError(f"{self.name}: port {p.name} names no monitor {p.region!r}")

    def _check_mirror(self) -> None:
        """A layout meshed as two mirror halves must be its own mirror image."""
        ym = self.mirror_y

        def image(r: Rect) -> tuple:
            return tuple(round(v, 9) for v in (r.x0, 2 * ym - r.y1, r.x1, 2 * ym - r.y0))

        def rounded(r: Rect) -> tuple:
            return tuple(round(v, 9) for v in r.as_tuple())

        if image(self.box) != rounded(self.box) or image(self.interior) != rounded(
                self.interior):
            raise GeometryError(f"{self.name}: box and crystal must be symmetric about "
                                f"y = {ym} to be meshed as mirror halves")
        pts = {(round(x, 9), round(y, 9), repr(inc.key())) for x, y, inc in self.inclusions()}
        if pts != {(x, round(2 * ym - y, 9), k) for x, y, k in pts}:
            raise GeometryError(f"{self.name}: the inclusions are not mirror symmetric about "
                                f"y = {ym}")
        named = {(n, rounded(r)) for n, r in list(self.monitors)
                 + [(c.name, c.rect) for c in self.cavities]}
        if named != {(mirrored_name(n), image(r)) for n, r in list(self.monitors)
                     + [(c.name, c.rect) for c in self.cavities]}:
            raise GeometryError(f"{self.name}: monitors and cavities are not mirror symmetric "
                                f"about y = {ym}")
        for c in self.cavities:
            if c.rect.y0 < ym < c.rect.y1 and not np.array_equal(c.design, c.design[::-1]):
                raise GeometryError(f"{self.name}: {c.name} crosses the mirror line y = {ym} "
                                    "with a design that is not mirror symmetric")
        segs = {(n, tuple(round(v, 9) for v in s.as_tuple())) for n, s in self.lines}
        for n, sg in self.lines:
            a = (round(sg.x0, 9), round(2 * ym - sg.y0, 9), round(sg.x1, 9),
                 round(2 * ym - sg.y1, 9))
            b = (a[2], a[3], a[0], a[1])
            if (mirrored_name(n), a) not in segs and (mirrored_name(n), b) not in segs:
                raise GeometryError(f"{self.name}: line {n} has no mirror image about "
                                    f"y = {ym}")

    def key(self) -> dict:
        """Canonical, JSON-serialisable description (for content hashes)."""
        return {
            "name": self.name,
            "box": self.box.as_tuple(),
            "interior": self.interior.as_tuple(),
            "blocks": [(b.x0, b.y0, b.nx, b.ny, b.inclusion.key(), sorted(b.removed))
                       for b in self.blocks],
            "strips": [s.as_tuple() for s in self.strips],
            "cavities": [c.key() for c in self.cavities],
            "monitors": [(n, r.as_tuple()) for n, r in self.monitors],
            "lines": [(n, s.as_tuple()) for n, s in self.lines],
            "periodic": list(self.periodic),
            "boundary_segments": self.boundary_segments,
            **({"ports": [p.key() for p in self.ports], "objective": self.objective}
               if self.ports else {}),
            **({"mirror_y": self.mirror_y} if self.mirror_y is not None else {}),
        }

    def geometry_key(self) -> dict:
        """:meth:`key` without what does not change the mesh (ports, objective)."""
        key = self.key()
        key.pop("ports", None)
        key.pop("objective", None)
        return key


def layout_from_key(key: dict) -> Layout:
    """Rebuild a :class:`Layout` from its :meth:`Layout.key` (e.g. read back from JSON)."""
    def design(c):
        n = int(c["N"])
        return np.array([int(ch) for ch in c["design"]], dtype=np.int8).reshape(n, n)

    return Layout(
        key["name"], Rect(*key["box"]), Rect(*key["interior"]),
        tuple(Block(x0, y0, nx, ny, inclusion_from_key(r), frozenset(tuple(ij) for ij in rem))
              for x0, y0, nx, ny, r, rem in key["blocks"]),
        tuple(Rect(*s) for s in key["strips"]),
        tuple(CavityCell(c["name"], c["x0"], c["y0"], design(c), c["size"])
              for c in key["cavities"]),
        tuple((n, Rect(*r)) for n, r in key["monitors"]),
        tuple((n, Segment(*g)) for n, g in key["lines"]),
        tuple(key["periodic"]),
        int(key.get("boundary_segments", 0)),
        tuple(Port(n, ln, tuple(nv), reg, kind) for n, ln, nv, reg, kind in key.get("ports", [])),
        key.get("objective", ""),
        key.get("mirror_y"),
    )


_MIRRORED_WORDS = (("top", "bottom"), ("up", "down"))


def mirrored_name(name: str) -> str:
    """The group name of the mirror image (about a horizontal line) of group ``name``.

    ``top`` and ``bottom``, ``up`` and ``down`` swap (``pml_top`` <-> ``pml_bottom``,
    ``gamma_up`` <-> ``gamma_down``); every other name is its own image.
    """
    parts = name.split("_")
    swap = {a: b for pair in _MIRRORED_WORDS for a, b in (pair, pair[::-1])}
    return "_".join(swap.get(p, p) for p in parts)


def _disc_in_rect(x: float, y: float, r: float, rect: Rect) -> float:
    """Area of the disc of radius r at (x, y) inside ``rect`` (exact to quadrature)."""
    from scipy.integrate import quad

    def chord(t):
        s = math.sqrt(max(r * r - (t - x) ** 2, 0.0))
        return max(0.0, min(rect.y1, y + s) - max(rect.y0, y - s))

    a, b = max(rect.x0, x - r), min(rect.x1, x + r)
    if b <= a:
        return 0.0
    pts = [p for p in (x, rect.x0, rect.x1, x - math.sqrt(max(r * r - (rect.y0 - y) ** 2, 0)),
                       x + math.sqrt(max(r * r - (rect.y0 - y) ** 2, 0)),
                       x - math.sqrt(max(r * r - (rect.y1 - y) ** 2, 0)),
                       x + math.sqrt(max(r * r - (rect.y1 - y) ** 2, 0))) if a < p < b]
    return quad(chord, a, b, points=pts or None, epsabs=1e-14, epsrel=1e-13, limit=200)[0]


# ====================================================================== building blocks
def w1_section(x0: float, nx: int, w: float, n_below: int, n_above: int, radius: float):
    """Two half-crystals of ``n_below`` and ``n_above`` rows around a strip |y| <= w/2."""
    below = Block(x0, -0.5 * w - n_below, nx, n_below, radius)
    above = Block(x0, 0.5 * w, nx, n_above, radius)
    strips = (Rect(x0, -0.5 * w, x0 + nx, 0.5 * w),) if w > 0 else ()
    return below, above, strips


def unit_cell(lattice: Lattice) -> Layout:
    """The square unit cell [-1/2, 1/2]^2 with one centred hole, periodic in x and y."""
    box = Rect(-0.5, -0.5, 0.5, 0.5)
    block = Block(-0.5, -0.5, 1, 1, inclusion_of(lattice))
    return Layout("unit_cell", box, box, (block,), periodic=("x", "y"))


def waveguide_supercell(lattice: Lattice, waveguide: Waveguide, *,
                        periodic_y: bool = True) -> Layout:
    """One column of the W1 waveguide: ``n_rows`` cells on each side of the strip.

    The supercell spans x in [-1/2, 1/2] and is periodic in x. With ``periodic_y`` (the
    default) it is periodic in y as well, so it models an array of guides ``2 n_rows + w``
    apart: no free surfaces, hence no surface states in the gap, and for enough rows the
    guides do not couple. Without it, top and bottom are traction-free.
    """
    n = int(waveguide.n_rows)
    below, above, strips = w1_section(-0.5, 1, waveguide.w, n, n, inclusion_of(lattice))
    box = Rect(-0.5, below.y0, 0.5, above.y0 + n)
    return Layout("waveguide_supercell", box, box, (below, above), strips,
                  periodic=("x", "y") if periodic_y else ("x",))


def drop_filter(
    config: DeviceConfig | None = None,
    *,
    lattice: Lattice | None = None,
    waveguide: Waveguide | None = None,
    cavity: Cavity | None = None,
    ports: Ports | None = None,
    pml=None,
    repair: bool = False,
    with_cavity: bool = True,
) -> Layout:
    """The waveguide-cavity drop filter of the paper's Fig. 1.

    A W1 waveguide along x (strip |y| <= w/2) through an ``n_cols`` x ``2 n_rows`` lattice,
    one pixel cavity in the upper half-crystal with ``H`` intact rows between it and the
    strip, a line source and Gamma_in near the left end, Gamma_out and Sigma_out near the
    right end, PMLs on the four sides with the lattice continued into them.

    Args:
        config: a :class:`DeviceConfig`; the keyword arguments override its parts.
        lattice: hole lattice.
        waveguide: strip width, rows on each side, columns.
        cavity: pixel design, its distance H from the strip and its column.
        ports: source, Gamma lines and Sigma_out.
        pml: absorbing layer thicknesses (in cells).
        repair: remove solid islands of the cavity design instead of raising.
        with_cavity: ``False`` gives the straight waveguide with a normal lattice cell in
            place of the cavity: the reference model of the transmission T.

    Returns:
        The layout.
    """
    cfg = config or DeviceConfig()
    lattice = lattice or cfg.lattice
    wg = waveguide or cfg.waveguide
    cav = cavity or cfg.cavity
    ports = ports or cfg.ports
    pml = pml or cfg.pml
    n_cols, n_rows = int(wg.n_cols), int(wg.n_rows)
    w = strip_width(wg, "drop filter")
    column, _ = cavity_place(cav, n_rows, n_cols, "drop filter")
    _, _, x_out = line_positions(ports, n_cols, "drop filter")
    left, right, bottom, top = pml_cells(pml)
    below, above, strips = w1_section(-left, left + n_cols + right, w,
                                       n_rows + bottom, n_rows + top, inclusion_of(lattice))
    # The cavity replaces cell (column, H) of the upper half-crystal (row 0 touches the strip).
    # the reference restores the cell, so its design is not checked
    design = check_connected(cav.pixels, repair=repair) if with_cavity else cav.pixels
    i, j = column + left, int(cav.H)
    cell = above.cell(i, j)
    above = above.without(i, j)
    cavities = (CavityCell("cavity", cell.x0, cell.y0, design),)
    interior = Rect(0.0, -0.5 * w - n_rows, float(n_cols), 0.5 * w + n_rows)
    box = Rect(-left, below.y0, n_cols + right, above.y0 + above.ny)
    sigma = Rect(n_cols - ports.sigma_length, -0.5 * w, float(n_cols), 0.5 * w)
    lines = tuple((name, Segment(x, -0.5 * w, x, 0.5 * w)) for name, x in
                  (("source", ports.source_x), ("gamma_in", ports.gamma_in_x),
                   ("gamma_out", x_out)))
    layout = Layout(
        "drop_filter", box, interior, (below, above), strips, cavities=cavities,
        monitors=(("sigma_out", sigma),), lines=lines, ports=guide_ports(),
    )
    return layout if with_cavity else layout.reference("straight_waveguide")


def guide_ports(normal: tuple[float, float] = (1.0, 0.0)) -> tuple[Port, ...]:
    """The input port on ``gamma_in`` and the output port on ``gamma_out`` + ``sigma_out``."""
    return (Port("in", "gamma_in", normal, kind="input"),
            Port("out", "gamma_out", normal, region="sigma_out"))


def pml_cells(pml) -> tuple[int, int, int, int]:
    """(left, right, bottom, top) thicknesses of a :class:`~pncdolfinx.params.PML`."""
    return int(pml.left), int(pml.right), int(pml.bottom), int(pml.top)


def strip_width(waveguide: Waveguide, device: str) -> float:
    """The W1 strip width, which a device with ports needs > 0."""
    w = float(waveguide.w)
    if w <= 0:
        raise GeometryError(f"{device}: Waveguide.w = {w} must be > 0 (the strip carries "
                            "the guided wave, the ports and Sigma_out)")
    return w


def cavity_place(cav: Cavity, n_rows: int, n_cols: int, device: str,
                 param: str = "Cavity") -> tuple[int, int]:
    """(column, H) of a cavity H rows above a strip in a section of ``n_cols`` columns."""
    if not 0 <= cav.H <= n_rows - 1:
        raise GeometryError(f"{device}: {param}.H = {cav.H} rows is too large for "
                            f"Waveguide.n_rows = {n_rows}: need 0 <= H <= n_rows - 1")
    column = n_cols // 2 if cav.column is None else int(cav.column)
    if not 0 <= column < n_cols:
        raise GeometryError(f"{device}: {param}.column = {column} must lie in "
                            f"[0, {n_cols - 1}]")
    return column, int(cav.H)


def line_positions(ports: Ports, n_cols: float, device: str) -> tuple[float, float, float]:
    """X of the source, Gamma_in and Gamma_out along a guide of ``n_cols`` cells.

    Counted from the guide's input end; Gamma_out lies ``gamma_out_x`` before the other end
    and Sigma_out ends there.
    """
    x_out = n_cols - ports.gamma_out_x
    for name in ("source_x", "gamma_in_x"):
        if not 0 < getattr(ports, name) < n_cols:
            raise GeometryError(f"{device}: Ports.{name} = {getattr(ports, name)} puts the "
                                f"line outside the strip of the crystal (0 < x < {n_cols}): "
                                "it would lie in the PML")
    if not ports.gamma_in_x < x_out:
        raise GeometryError(
            f"{device}: Gamma_in (x = {ports.gamma_in_x}) must lie left of Gamma_out "
            f"(x = n_cols - gamma_out_x = {x_out}) in a crystal of {n_cols} columns")
    if ports.sigma_length > n_cols - ports.gamma_in_x:
        raise GeometryError(f"{device}: Ports.sigma_length = {ports.sigma_length} does not "
                            f"fit right of Gamma_in in {n_cols} columns")
    return ports.source_x, ports.gamma_in_x, x_out


#: The name of :func:`cavity_cell_alone`'s layouts (meshed whole, never as mirror halves).
CAVITY_CELL = "cavity_cell"


def cavity_cell_alone(cell: CavityCell, segments: int) -> Layout:
    """The cavity cell by itself, its sides split into ``segments`` equal parts."""
    r = cell.rect
    return Layout(CAVITY_CELL, r, r, (), cavities=(cell,), boundary_segments=segments)


def point_defect(lattice: Lattice, cavity: Cavity, *, n_cells: int = 3, pml: int = 2,
                 repair: bool = False) -> Layout:
    """A cavity cell in the bulk crystal: ``n_cells`` rings of holes, then a PML of ``pml``.

    The model is centred on the cavity (at the origin), so it has the full symmetry of the
    square: the right device for the cavity's own modes and their symmetry.
    """
    n = 2 * n_cells + 1 + 2 * pml
    x0 = -0.5 * n
    block = Block(x0, x0, n, n, inclusion_of(lattice))
    i = n // 2
    design = check_connected(cavity.pixels, repair=repair)
    cell = block.cell(i, i)
    box = block.rect
    inner = 0.5 * (2 * n_cells + 1)
    return Layout("point_defect", box, Rect(-inner, -inner, inner, inner), (block.without(i, i),),
                  cavities=(CavityCell("cavity", cell.x0, cell.y0, design),))


def homogeneous_strip(length: float = 8.0, height: float = 1.0, *, pml: int = 4,
                      source_x: float = 2.0, gamma_in_x: float = 3.0,
                      gamma_out_x: float = 6.0, sigma_length: float = 1.0,
                      gamma_back_x: float = 1.0) -> Layout:
    """A solid strip without holes, PMLs at both ends: a verification device.

    The strip spans 0 <= x <= ``length`` and |y| <= ``height``/2 between PMLs of ``pml``
    cells; source and flux lines run across the whole height (``gamma_back`` lies left of
    the source, to measure the backward wave); Sigma_out ends at the right end of the
    physical region.
    """
    h = 0.5 * height
    box = Rect(-pml, -h, length + pml, h)
    interior = Rect(0.0, -h, length, h)
    lines = tuple((name, Segment(x, -h, x, h)) for name, x in
                  (("source", source_x), ("gamma_in", gamma_in_x), ("gamma_out", gamma_out_x),
                   ("gamma_back", gamma_back_x)))
    sigma = Rect(length - sigma_length, -h, length, h)
    return Layout("strip", box, interior, (), (interior,), monitors=(("sigma_out", sigma),),
                  lines=lines, ports=guide_ports())
