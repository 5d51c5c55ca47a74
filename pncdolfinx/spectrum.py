"""Transmission spectra of a device: the workflow behind ``pnc spectrum``.

For every frequency the device and its reference (the same model with a normal lattice
cell in place of the cavity) are solved; from the fields come the fluxes through Gamma_in
and Gamma_out, the paper's objective E(W) over Sigma_out, the transmission
T = Phi_out(device) / Phi_out(reference) and the paper's in-run ratio Phi_out / Phi_in.
A uniform sweep is refined adaptively around each dip and peak until its FWHM holds enough
samples (:func:`pncdolfinx.analysis.spectra.refinement_points`). Every solved frequency is
appended to ``points.jsonl`` in the output folder as it finishes, so a crash loses at most
the frequency in flight and a rerun with the same configuration continues from there.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from pncdolfinx.analysis.reflection import fit_bloch_waves
from pncdolfinx.analysis.spectra import Resonance, find_resonances, refinement_points
from pncdolfinx.geometry.layouts import drop_filter
from pncdolfinx.params import DeviceConfig, Sweep, omega_hat_from_W

__all__ = ["DeviceModel", "PMLCheck", "Spectrum", "check_pml", "compute_spectrum"]

_QUANTITIES = ("phi_in", "phi_out", "E", "phi_out_ref", "phi_in_ref", "E_ref")


class DeviceModel:
    """Harmonic problems of a device and of its reference, ready to be swept.

    Args:
        cfg: device configuration.
        polarization: ``"sh"`` or ``"inplane"``.
        comm: MPI communicator.
        cache: mesh cache folder.
        reference: also build the reference model (needed for T).
        force: line-source amplitude.
    """

    def __init__(self, cfg: DeviceConfig, polarization: str, *, comm=None, cache=None,
                 reference: bool = True, force: float = 1.0):
        from mpi4py import MPI

        from pncdolfinx.meshing import create_mesh
        from pncdolfinx.solvers.harmonic import HarmonicProblem

        self.cfg, self.polarization, self.force = cfg, polarization, force
        self.comm = comm or MPI.COMM_WORLD
        lay = cfg.layout()
        self.mesh = create_mesh(lay, cfg.resolution, self.comm, cache=cache)
        kw = {"polarization": polarization, "lam_hat": cfg.material.lam_hat, "pml": cfg.pml,
              "degree": cfg.resolution.degree, "force": force}
        self.device = HarmonicProblem(self.mesh, **kw)
        self.reference = None
        if reference:
            ref = drop_filter(cfg, with_cavity=False)
            self.ref_mesh = create_mesh(ref, cfg.resolution, self.comm, cache=cache)
            self.reference = HarmonicProblem(self.ref_mesh, **kw)

    @property
    def dofs(self) -> int:
        """Global number of dofs of the device model."""
        im = self.device.V.dofmap.index_map
        return int(im.size_global * self.device.V.dofmap.index_map_bs)

    def evaluate(self, W: float) -> dict[str, float]:
        """Fluxes of device (and reference) at normalized frequency W."""
        om = float(omega_hat_from_W(W))
        out = {"W": float(W)}
        u = self.device.solve(om)
        out["phi_in"] = self.device.line_flux(u, om, "gamma_in")
        out["phi_out"] = self.device.line_flux(u, om, "gamma_out")
        out["E"] = self.device.area_flux(u, om, "sigma_out")
        if self.reference is not None:
            ur = self.reference.solve(om)
            out["phi_in_ref"] = self.reference.line_flux(ur, om, "gamma_in")
            out["phi_out_ref"] = self.reference.line_flux(ur, om, "gamma_out")
            out["E_ref"] = self.reference.area_flux(ur, om, "sigma_out")
        self.last_field = u
        return out


@dataclass
class Spectrum:
    """A sampled transmission spectrum and its resonances."""

    polarization: str
    W: np.ndarray
    T: np.ndarray
    ratio: np.ndarray
    E: np.ndarray
    points: list[dict]
    resonances: list[Resonance] = field(default_factory=list)
    dofs: int = 0
    seconds_per_frequency: float = 0.0

    def to_dict(self) -> dict:
        """JSON-ready dict (the layout of ``spectrum.json``)."""
        return {"polarization": self.polarization, "W": self.W.tolist(), "T": self.T.tolist(),
                "ratio": self.ratio.tolist(), "E": self.E.tolist(), "points": self.points,
                "resonances": [r.to_dict() for r in self.resonances], "dofs": self.dofs,
                "seconds_per_frequency": self.seconds_per_frequency,
                "definitions": {"T": "Phi_out(device) / Phi_out(reference lattice cell)",
                                "ratio": "Phi_out / Phi_in (the paper's in-run ratio)",
                                "E": "area average of <P_x> over Sigma_out (Eq. 5)"}}

    def save(self, path: str | Path) -> Path:
        """Write ``spectrum.json``."""
        path = Path(path)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1))
        tmp.replace(path)
        return path


def _assemble(points: list[dict], polarization: str, sweep: Sweep, dofs: int,
              seconds: float) -> Spectrum:
    pts = sorted(points, key=lambda p: p["W"])
    W = np.array([p["W"] for p in pts])
    ratio = np.array([p["phi_out"] / p["phi_in"] if p["phi_in"] else np.nan for p in pts])
    T = np.array([p["phi_out"] / p["phi_out_ref"] if p.get("phi_out_ref") else np.nan
                  for p in pts])
    E = np.array([p["E"] for p in pts])
    curve = T if np.isfinite(T).all() else ratio
    res = find_resonances(W, curve, prominence=sweep.prominence)
    return Spectrum(polarization, W, T, ratio, E, pts, res, dofs, seconds)


def _run_key(cfg: DeviceConfig, sweep: Sweep) -> str:
    blob = json.dumps({"layout": cfg.layout().key(), "material": asdict(cfg.material),
                       "pml": asdict(cfg.pml), "resolution": asdict(cfg.resolution),
                       "polarization": sweep.polarization, "force": sweep.force},
                      sort_keys=True, default=float)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _load_points(path: Path | None, key: str) -> list[dict]:
    if path is None or not path.exists():
        return []
    pts = []
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:  # a line cut by a crash: drop it
            continue
        if rec.get("key") == key:
            pts.append(rec["point"])
    return pts


def compute_spectrum(cfg: DeviceConfig, sweep: Sweep, *, comm=None, cache=None,
                     outdir: str | Path | None = None, progress=None,
                     model: DeviceModel | None = None) -> Spectrum:
    """Uniform sweep plus adaptive refinement of every resonance.

    Args:
        cfg: the device.
        sweep: range, refinement and budget.
        comm: MPI communicator.
        cache: mesh cache folder.
        outdir: folder for ``points.jsonl`` (resumable record of solved frequencies).
        progress: optional callback ``progress(message)``.
        model: a prebuilt :class:`DeviceModel` (else one is built).

    Returns:
        The :class:`Spectrum`.
    """
    model = model or DeviceModel(cfg, sweep.polarization, comm=comm, cache=cache,
                                 force=sweep.force)
    comm = model.comm
    key = _run_key(cfg, sweep)
    record = Path(outdir) / "points.jsonl" if outdir is not None else None
    points = _load_points(record, key) if comm.rank == 0 else []
    points = comm.bcast(points, root=0)
    done = {round(p["W"], 12) for p in points}
    if points and progress:
        progress(f"resuming: {len(points)} frequencies already solved")
    timings: list[float] = []

    def run(Ws) -> None:
        for W in Ws:
            if round(float(W), 12) in done:
                continue
            if len(points) >= sweep.max_solves:
                return
            t0 = time.perf_counter()
            p = model.evaluate(float(W))
            timings.append(time.perf_counter() - t0)
            points.append(p)
            done.add(round(float(W), 12))
            if record is not None and comm.rank == 0:
                with record.open("a") as f:
                    f.write(json.dumps({"key": key, "point": p}) + "\n")
            if progress:
                t = p["phi_out"] / p["phi_out_ref"] if p.get("phi_out_ref") else float("nan")
                progress(f"[{len(points):3d}/{sweep.max_solves}] W = {W:.7f}  T = {t:.4f}  "
                         f"Phi_out/Phi_in = {p['phi_out'] / p['phi_in']:.4f}  "
                         f"({timings[-1]:.1f} s)")

    run(np.linspace(sweep.W_min, sweep.W_max, sweep.n_points))
    while len(points) < sweep.max_solves:
        spec = _assemble(points, sweep.polarization, sweep, model.dofs, 0.0)
        new = refinement_points(spec.W, spec.resonances, min_samples=sweep.min_fwhm_samples,
                                max_q=sweep.max_q)
        new = new[(new > 0)]
        if not len(new):
            break
        run(new)
    seconds = float(np.mean(timings)) if timings else 0.0
    return _assemble(points, sweep.polarization, sweep, model.dofs, seconds)


# ====================================================================== PML check
@dataclass
class PMLCheck:
    """Power reflection of the PMLs of a straight PnC waveguide, per frequency."""

    polarization: str
    W: list[float]
    reflection: list[float]
    k_over_pi: list[float]
    ratio: list[float]

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return asdict(self)


def check_pml(cfg: DeviceConfig, polarization: str, W_list, *, comm=None, cache=None,
              progress=None) -> PMLCheck:
    """Reflection of the guided wave at the right-hand PML of the straight waveguide.

    The field is sampled on the strip's centre line once per lattice period, at the hole
    centres' x and at the cell edges (both mirror planes of a cell), between Gamma_in and
    two cells before the absorber; forward and backward Bloch waves are fitted
    (:func:`pncdolfinx.analysis.reflection.fit_bloch_waves`) and the power reflection is the
    mean over the two sample lines.
    """
    from mpi4py import MPI

    from pncdolfinx.meshing import create_mesh
    from pncdolfinx.solvers.harmonic import HarmonicProblem
    from pncdolfinx.solvers.sampling import sample

    comm = comm or MPI.COMM_WORLD
    lay = drop_filter(cfg, with_cavity=False)
    dm = create_mesh(lay, cfg.resolution, comm, cache=cache)
    hp = HarmonicProblem(dm, polarization=polarization, lam_hat=cfg.material.lam_hat,
                         pml=cfg.pml, degree=cfg.resolution.degree)
    n_cols = cfg.waveguide.n_cols
    first = int(np.ceil(cfg.ports.gamma_in_x))
    cells = np.arange(first, n_cols - 2)
    if len(cells) < 4:
        raise ValueError(f"the guide is too short to fit Bloch waves: {len(cells)} cells between "
                         "Gamma_in and the right PML, need 4")
    out = PMLCheck(polarization, [], [], [], [])
    for W in W_list:
        om = float(omega_hat_from_W(W))
        u = hp.solve(om)
        refl, ks = [], []
        for off in (0.5, 0.0):
            vals, _ = sample(u, np.column_stack([cells + off, np.zeros(len(cells))]))
            fit = fit_bloch_waves(vals[:, 0])
            refl.append(fit.reflection)
            ks.append(fit.k / np.pi)
        ratio = hp.line_flux(u, om, "gamma_out") / hp.line_flux(u, om, "gamma_in")
        out.W.append(float(W))
        out.reflection.append(float(np.mean(refl)))
        out.k_over_pi.append(float(np.mean(ks)))
        out.ratio.append(float(ratio))
        if progress:
            progress(f"{polarization} W = {W:.7f}: PML power reflection {out.reflection[-1]:.2e}"
                     f", Bloch k = {out.k_over_pi[-1]:.3f} pi/a, Phi_out/Phi_in = {ratio:.4f}")
    return out
