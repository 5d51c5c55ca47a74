"""Band structures of the hole lattice and dispersion of the W1 waveguide.

This is the workflow behind ``pnc bands``: it meshes the unit cell and the waveguide
supercell (:mod:`pncdolfinx.meshing`), solves Bloch eigenproblems
(:mod:`pncdolfinx.solvers.bloch`) and finds gaps and guided modes
(:mod:`pncdolfinx.analysis.gaps`). Frequencies are reported as the normalized frequency W
(:func:`pncdolfinx.params.W_from_omega_hat`).

Waveguide modes come from a supercell one lattice column wide, with ``n_rows`` rows on each
side of the strip, periodic in x (Bloch wave number k_x) and in y (k_y = 0: an array of
guides far apart, so no free surfaces and no surface states). Bulk modes of the supercell
fall inside the *projected bands* (the unit-cell bands at the same k_x over all k_y); modes
outside them are guided by the strip. Each guided mode is labelled symmetric or
antisymmetric about the strip's centre line y = 0 from the overlap of the mode with its
mirror image.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from pncdolfinx.analysis.dispersion import branch_crossings
from pncdolfinx.analysis.gaps import Gap, find_gaps, gaps_violated
from pncdolfinx.analysis.symmetry import MIRRORS, mirror_overlap
from pncdolfinx.geometry.layouts import unit_cell, waveguide_supercell
from pncdolfinx.params import (
    W_DEFINITION,
    Bands,
    DeviceConfig,
    W_from_omega_hat,
    omega_hat_from_W,
)

__all__ = [
    "BandStudy",
    "UnitCellBands",
    "WaveguideDispersion",
    "compute_bands",
    "mirror_parity",
    "unit_cell_bands",
    "waveguide_dispersion",
]


@dataclass
class UnitCellBands:
    """Bands of one polarization along a k path, with the complete gaps."""

    polarization: str
    ks: np.ndarray
    x: np.ndarray
    labels: list[str]
    ticks: np.ndarray
    W: np.ndarray
    gaps: list[Gap]
    interior: dict = field(default_factory=dict)
    dofs: int = 0
    seconds_per_k: float = 0.0

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {"polarization": self.polarization, "k": self.ks.tolist(), "x": self.x.tolist(),
                "labels": self.labels, "ticks": self.ticks.tolist(), "W": self.W.tolist(),
                "gaps": [g.to_dict() for g in self.gaps], "interior_check": self.interior,
                "dofs": self.dofs, "seconds_per_k": self.seconds_per_k}


@dataclass
class WaveguideDispersion:
    """Projected bulk bands and supercell modes versus k_x (W units)."""

    polarization: str
    kx: np.ndarray
    projected: np.ndarray  # (n_kx, n_bands, 2): min and max over k_y of each bulk band
    modes: np.ndarray  # (n_kx, n_modes) supercell frequencies near mid-gap
    guided: np.ndarray  # (n_kx, n_modes) bool
    parity: np.ndarray  # (n_kx, n_modes) mirror overlap: +1 symmetric, -1 antisymmetric
    gap: Gap | None = None
    dofs: int = 0
    seconds_per_k: float = 0.0
    targets: tuple[float, ...] = ()

    def guided_count(self) -> np.ndarray:
        """Number of guided modes at each k_x."""
        return self.guided.sum(axis=1)

    def crossings(self, w: float) -> list[tuple[float, int]]:
        """``(k_x, parity)`` where a guided branch crosses frequency ``w``."""
        return branch_crossings(self.kx, self.modes, self.guided, self.parity, w,
                                gap=(self.gap.lower, self.gap.upper))

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {"polarization": self.polarization, "kx": self.kx.tolist(),
                "projected": self.projected.tolist(), "modes": self.modes.tolist(),
                "target_crossings": {repr(w): self.crossings(w) for w in self.targets},
                "guided": self.guided.tolist(), "parity": self.parity.tolist(),
                "gap": self.gap.to_dict() if self.gap else None, "dofs": self.dofs,
                "seconds_per_k": self.seconds_per_k}


@dataclass
class BandStudy:
    """Everything ``pnc bands`` computes."""

    r_over_a: float
    lam_hat: float
    W_definition: str
    unit_cell: dict[str, UnitCellBands]
    waveguide: dict[str, WaveguideDispersion]
    targets: dict[str, list[float]]
    resolution: dict

    def to_dict(self) -> dict:
        """JSON-ready dict (the layout of ``bands.json``)."""
        return {"r_over_a": self.r_over_a, "lam_hat": self.lam_hat,
                "W_definition": self.W_definition, "resolution": self.resolution,
                "targets": self.targets,
                "unit_cell": {p: b.to_dict() for p, b in self.unit_cell.items()},
                "waveguide": {p: d.to_dict() for p, d in self.waveguide.items()}}

    def save(self, path: str | Path) -> Path:
        """Write ``bands.json``."""
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=1))
        return path


# ====================================================================== unit cell
def _problem(dm, polarization: str, lam_hat: float, degree: int, periodic=("x", "y")):
    from pncdolfinx.solvers.bloch import BlochProblem

    return BlochProblem(dm.mesh, polarization=polarization, lam_hat=lam_hat, degree=degree,
                        periodic=periodic)


def _interior_points(n: int, seed: int = 0) -> np.ndarray:
    """Points strictly inside the irreducible zone 0 < k_y < k_x < pi (seeded)."""
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        kx, ky = rng.uniform(0.02, 0.98, 2) * np.pi
        if ky < kx - 0.02:
            pts.append((kx, ky))
    return np.array(pts).reshape(-1, 2)


def unit_cell_bands(problem, study: Bands, *, progress=None) -> UnitCellBands:
    """Bands along ``study.path`` and the complete gaps, with the interior check.

    Args:
        problem: a :class:`~pncdolfinx.solvers.bloch.BlochProblem` on the unit cell.
        study: what to compute.
        progress: optional callback ``progress(message)``.
    """
    from pncdolfinx.solvers.bloch import band_structure, high_symmetry_path, path_coordinate

    ks, labels, ticks = high_symmetry_path(study.path, study.n_per_segment)
    t0 = time.perf_counter()
    W = W_from_omega_hat(band_structure(problem, ks, study.n_bands))
    seconds = (time.perf_counter() - t0) / len(ks)
    gaps = find_gaps(W)
    interior: dict = {}
    if study.n_interior:
        inner = _interior_points(study.n_interior)
        Wi = W_from_omega_hat(band_structure(problem, inner, study.n_bands))
        bad = gaps_violated(gaps, Wi, tol=1e-6)
        interior = {"samples": len(inner), "edges_on_path": not bad,
                    "intrusions": [{"gap": g.to_dict(), "depth": d} for g, d in bad]}
        if bad:  # the true complete gaps come from all samples together
            gaps = find_gaps(np.vstack([W, Wi]))
    if progress:
        progress(f"{problem.polarization}: {len(ks)} k-points, {seconds:.3f} s each, gaps "
                 + ", ".join(f"{g.lower:.4f}-{g.upper:.4f} ({100 * g.relative:.1f}%)"
                             for g in gaps))
    return UnitCellBands(problem.polarization, ks, path_coordinate(ks), list(labels),
                         np.asarray(ticks), W, gaps, interior, int(problem.A.getSize()[0]),
                         seconds)


# ====================================================================== waveguide
def mirror_parity(u, points: np.ndarray, polarization: str) -> float:
    """Overlap of a mode with its mirror image about y = 0 (+1 even, -1 odd).

    Args:
        u: the mode (a DOLFINx Function).
        points: (n, 2) sample points; each is paired with its own mirror image.
        polarization: ``"sh"`` (u_z) or ``"inplane"`` ((u_x, u_y) -> (u_x, -u_y)).
    """
    return mirror_overlap(u, points, MIRRORS["mirror_y"], polarization)


def _sample_grid(layout, n: int = 24) -> np.ndarray:
    box = layout.box
    ys = np.linspace(0.0, box.y1 - 1e-3, 6 * n)
    ys = np.concatenate([-ys[:0:-1], ys])  # symmetric about 0
    xs = np.linspace(box.x0 + 1e-3, box.x1 - 1e-3, n)
    return np.array([(x, y) for x in xs for y in ys])


def projected_bands(cell_problem, kx, n_ky: int, n_bands: int) -> np.ndarray:
    """Bulk bands projected on k_x: (n_kx, n_bands, 2), each band's min and max over k_y.

    Args:
        cell_problem: Bloch problem of the unit cell.
        kx: the k_x samples.
        n_ky: k_y points over [0, pi/a].
        n_bands: bands per k point.
    """
    from pncdolfinx.solvers.bloch import band_structure

    kx = np.asarray(kx, dtype=float)
    ky = np.linspace(0.0, np.pi, n_ky)
    grid = np.array([(a, b) for a in kx for b in ky])
    bulk = W_from_omega_hat(band_structure(cell_problem, grid, n_bands))
    bulk = bulk.reshape(len(kx), len(ky), -1)
    return np.stack([bulk.min(axis=1), bulk.max(axis=1)], axis=-1)


def guided_mask(modes, projected, gap: Gap) -> np.ndarray:
    """Which supercell modes (n_kx, n_modes) are guided: inside ``gap``, outside the bulk.

    ``projected`` is :func:`projected_bands` at the same k_x; a mode within 1e-4 of the
    gap's width of a projected band counts as bulk.
    """
    modes = np.asarray(modes, dtype=float)
    tol = 1e-4 * (gap.upper - gap.lower)
    in_bulk = np.zeros_like(modes, dtype=bool)
    for b in range(projected.shape[1]):
        lo, hi = projected[:, b, 0][:, None], projected[:, b, 1][:, None]
        in_bulk |= (modes >= lo - tol) & (modes <= hi + tol)
    return ~in_bulk & (modes > gap.lower) & (modes < gap.upper)


def waveguide_dispersion(cfg: DeviceConfig, polarization: str, gap: Gap, cell_problem,
                         study: Bands, *, comm=None, cache=None,
                         progress=None) -> WaveguideDispersion:
    """Guided modes of the W1 waveguide inside ``gap``, over the projected bulk bands.

    Args:
        cfg: the device configuration (lattice, waveguide, material, resolution).
        polarization: ``"sh"`` or ``"inplane"``.
        gap: the complete gap (W units) the guided modes are looked for in.
        cell_problem: Bloch problem of the unit cell (for the projected bands).
        study: k_x / k_y sampling and number of supercell modes.
        comm: MPI communicator.
        cache: mesh cache folder.
        progress: optional callback ``progress(message)``.
    """
    from pncdolfinx.meshing import create_mesh

    kx = np.linspace(0.0, np.pi, study.n_kx)
    projected = projected_bands(cell_problem, kx, study.n_ky, study.n_bands)

    layout = waveguide_supercell(cfg.lattice, cfg.waveguide)
    dm = create_mesh(layout, cfg.resolution, comm, cache=cache)
    prob = _problem(dm, polarization, cfg.material.lam_hat, cfg.resolution.degree)
    mid = omega_hat_from_W(0.5 * (gap.lower + gap.upper))
    points = _sample_grid(layout)
    n = study.n_modes
    modes = np.full((len(kx), n), np.nan)
    parity = np.zeros((len(kx), n))
    t0 = time.perf_counter()
    for i, k in enumerate(kx):
        om, vecs = prob.solve((k, 0.0), n, shift=float(mid) ** 2, return_vectors=True)
        modes[i] = W_from_omega_hat(om)
        parity[i] = [mirror_parity(v, points, polarization) for v in vecs]
        if progress:
            progress(f"{polarization} supercell k_x = {k / np.pi:.3f} pi: "
                     f"{np.sum((modes[i] > gap.lower) & (modes[i] < gap.upper))} modes in gap")
    seconds = (time.perf_counter() - t0) / len(kx)
    guided = guided_mask(modes, projected, gap)
    targets = study.targets_sh if polarization == "sh" else study.targets_inplane
    return WaveguideDispersion(polarization, kx, projected, modes, guided, parity, gap,
                               int(prob.A.getSize()[0]), seconds, tuple(targets))


# ====================================================================== study
def compute_bands(cfg: DeviceConfig, study: Bands | None = None, *, comm=None, cache=None,
                  progress=None) -> BandStudy:
    """Unit-cell bands and gaps for each polarization, and the waveguide dispersion.

    Args:
        cfg: device configuration (lattice, material, waveguide, resolution).
        study: what to compute (default :class:`Bands`).
        comm: MPI communicator (default ``COMM_WORLD``).
        cache: mesh cache folder.
        progress: optional callback ``progress(message)``.
    """
    from mpi4py import MPI

    from pncdolfinx.meshing import create_mesh

    study = study or Bands()
    comm = comm or MPI.COMM_WORLD
    dm = create_mesh(unit_cell(cfg.lattice), cfg.resolution, comm, cache=cache)
    cells, guides = {}, {}
    for pol in study.polarizations:
        prob = _problem(dm, pol, cfg.material.lam_hat, cfg.resolution.degree)
        cells[pol] = unit_cell_bands(prob, study, progress=progress)
        if study.supercell and cells[pol].gaps:
            widest = max(cells[pol].gaps, key=lambda g: g.relative)
            guides[pol] = waveguide_dispersion(cfg, pol, widest, prob, study, comm=comm,
                                               cache=cache, progress=progress)
    targets = {"sh": list(study.targets_sh), "inplane": list(study.targets_inplane)}
    return BandStudy(cfg.lattice.r_over_a, cfg.material.lam_hat, W_DEFINITION, cells, guides,
                     {p: targets[p] for p in study.polarizations}, asdict(cfg.resolution))
