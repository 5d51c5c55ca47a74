"""Unit-cell inclusions: what a lattice cell holds, asked by the mesher and the validators.

An inclusion is the vacuum (and any solid inside it) of one lattice cell, centred on the
cell. The mesher, the analytic areas, the mesh grading and the layout checks ask the
inclusion, never a radius:

- ``outer_radius``: radius of the disc that contains all of the inclusion's vacuum (the
  validators keep that disc inside one region, and holes apart);
- ``vacuum_area()``: exact area of the vacuum;
- ``cut_tools(occ, x, y)``: OpenCASCADE surfaces to cut out of the solid at centre (x, y);
- ``narrow_places(x, y)``: points (px, py, width) where the solid or the vacuum inside the
  cell is narrowest, so the mesh is graded there (the ligaments between neighbouring cells
  are the lattice's business: they depend on the neighbours);
- ``key()``: a JSON-ready canonical description (content hashes of meshes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["CircularHole", "Inclusion", "ResonantHole", "inclusion_from_key", "inclusion_of"]


class Inclusion:
    """Protocol of a unit-cell inclusion (see the module docstring)."""

    outer_radius: float

    def vacuum_area(self) -> float:  # pragma: no cover - protocol
        """Exact area of the vacuum."""
        raise NotImplementedError

    def cut_tools(self, occ, x: float, y: float) -> list[tuple[int, int]]:  # pragma: no cover
        """OCC surfaces (dim, tag) to cut from the solid for an inclusion centred at (x, y)."""
        raise NotImplementedError

    def narrow_places(self, x: float, y: float) -> list[tuple[float, float, float]]:
        """Internal narrow places (px, py, width) of an inclusion centred at (x, y)."""
        return []

    def key(self):  # pragma: no cover - protocol
        """Canonical JSON-ready description."""
        raise NotImplementedError


@dataclass(frozen=True)
class CircularHole(Inclusion):
    """A circular vacuum hole of radius ``r``."""

    r: float

    @property
    def outer_radius(self) -> float:
        """The hole's radius."""
        return self.r

    def vacuum_area(self) -> float:
        """Pi r^2."""
        return math.pi * self.r * self.r

    def cut_tools(self, occ, x, y):
        """One disc."""
        return [(2, occ.addDisk(x, y, 0.0, self.r, self.r))]

    def key(self):
        """The radius alone (the layout key of a circular-hole block is unchanged)."""
        return self.r


def _bridge_area(rho: float, b: float) -> float:
    """Area of {x > 0, |y| < b/2, x^2 + y^2 < rho^2} (a bar from the centre to radius rho)."""
    h = 0.5 * b
    return h * math.sqrt(rho * rho - h * h) + rho * rho * math.asin(h / rho)


@dataclass(frozen=True)
class ResonantHole(Inclusion):
    """The locally resonant cell: a solid lump in a hole, held by four bridges.

    The vacuum is the annulus ``r_core < |x| < r`` minus four bars of width ``bridge``
    along +x, -x, +y and -y that join the lump to the matrix.

    Args:
        r: radius of the hole.
        r_core: radius of the solid lump (0 < r_core < r).
        bridge: width of each bridge (0 < bridge < r_core).
    """

    r: float
    r_core: float
    bridge: float

    def __post_init__(self):
        if not 0 < self.r_core < self.r:
            raise ValueError(f"resonant cell: need 0 < r_core ({self.r_core}) < r ({self.r})")
        if not 0 < self.bridge < self.r_core:
            raise ValueError(f"resonant cell: need 0 < bridge ({self.bridge}) < r_core "
                             f"({self.r_core})")

    @property
    def outer_radius(self) -> float:
        """The hole's radius."""
        return self.r

    def vacuum_area(self) -> float:
        """Annulus minus the four bridges' parts inside it (closed form)."""
        annulus = math.pi * (self.r**2 - self.r_core**2)
        bars = 4.0 * (_bridge_area(self.r, self.bridge) - _bridge_area(self.r_core, self.bridge))
        return annulus - bars

    def cut_tools(self, occ, x, y):
        """The annulus with the bridges left solid: four curved vacuum pieces."""
        outer = occ.addDisk(x, y, 0.0, self.r, self.r)
        core = occ.addDisk(x, y, 0.0, self.r_core, self.r_core)
        h, L = 0.5 * self.bridge, 1.2 * self.r
        bars = [occ.addRectangle(x - L, y - h, 0.0, 2 * L, self.bridge),
                occ.addRectangle(x - h, y - L, 0.0, self.bridge, 2 * L)]
        out, _ = occ.cut([(2, outer)], [(2, core)] + [(2, t) for t in bars])
        return list(out)

    def narrow_places(self, x, y):
        """The four bridges (width ``bridge``) and the annulus between lump and matrix."""
        mid = 0.5 * (self.r + self.r_core)
        gap = self.r - self.r_core
        out = []
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            out.append((x + dx * mid, y + dy * mid, min(self.bridge, gap)))
        s = mid / math.sqrt(2.0)
        for dx, dy in ((1, 1), (-1, 1), (1, -1), (-1, -1)):
            out.append((x + dx * s, y + dy * s, gap))
        return out

    def key(self):
        """``{"resonant": [r, r_core, bridge]}``."""
        return {"resonant": [self.r, self.r_core, self.bridge]}


def inclusion_of(lattice) -> Inclusion:
    """The inclusion of a :class:`~pncdolfinx.params.Lattice`."""
    if lattice.inclusion == "resonant":
        return ResonantHole(lattice.r_over_a, lattice.core_r_over_a, lattice.bridge_width)
    return CircularHole(lattice.r_over_a)


def inclusion_from_key(key) -> Inclusion:
    """Rebuild an inclusion from its :meth:`key`."""
    if isinstance(key, dict) and "resonant" in key:
        return ResonantHole(*key["resonant"])
    return CircularHole(float(key))
