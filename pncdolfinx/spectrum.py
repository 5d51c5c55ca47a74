"""Transmission spectra of a device: the workflow behind ``pnc spectrum``.

For every frequency the device and its reference (the same model with a normal lattice
cell in place of the cavity) are solved; from the fields come the fluxes through Gamma_in
and Gamma_out, the paper's objective E(W) over Sigma_out, the transmission
T = Phi_out(device) / Phi_out(reference) and the paper's in-run ratio Phi_out / Phi_in.
A uniform sweep is refined adaptively around each dip and peak until its FWHM holds enough
samples (:func:`pncdolfinx.analysis.spectra.refinement_points`). Every solved frequency is
appended to ``points.jsonl`` in the output folder as it finishes, every mode search to
``modes.jsonl``, and (low memory, where the device is solved at a batch of frequencies
before the reference) every device half to ``halves.jsonl``, so a crash loses at most the
solve in flight and a rerun with the same configuration continues from there.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from pncdolfinx.analysis.poles import Pole, pole_points
from pncdolfinx.analysis.reflection import fit_bloch_waves
from pncdolfinx.analysis.spectra import Resonance, find_resonances, refinement_points
from pncdolfinx.analysis.symmetry import with_parity
from pncdolfinx.atomic import write_json
from pncdolfinx.geometry.devices import device_layout, family_of, normalization_layout
from pncdolfinx.params import DeviceConfig, Sweep, omega_hat_from_W

__all__ = [
    "MIN_ELEMENTS_PER_WAVELENGTH",
    "POLE_TOL",
    "DeviceModel",
    "ModeRecord",
    "PMLCheck",
    "PowerBalance",
    "Spectrum",
    "check_pml",
    "check_resolution",
    "compute_spectrum",
    "eigen_estimates",
    "harmonic_problem",
    "measure",
    "model_key",
    "pole_spread",
    "power_balance",
    "q_agreement",
    "reference_problem",
]

MIN_ELEMENTS_PER_WAVELENGTH = 6.0

#: A frequency within this relative distance of a solved one is that one, on resume. A
#: resumed sweep's window and ladder come from a new mode solve, whose eigenfrequency can
#: differ from the first run's in its last digits (Fig. 11's P3 model: by 7e-14); the
#: closest samples a sweep places are 0.2 linewidths apart, 2e-9 relative at Q 1e8.
RESUME_TOL = 1e-10


def check_resolution(cfg: DeviceConfig, W_max: float, *, force: bool = False) -> float:
    """Elements per shear wavelength at W_max; an error below 6 unless ``force``.

    The shear wave is the slowest of the solid, lambda_t = a / W, so h_bulk = 0.1 a holds
    10 / W elements per wavelength (16 at W = 0.63).
    """
    from pncdolfinx.validation import ParameterError

    per = 1.0 / (W_max * cfg.resolution.h_bulk)
    if per < MIN_ELEMENTS_PER_WAVELENGTH and not force:
        h = 1.0 / (W_max * MIN_ELEMENTS_PER_WAVELENGTH)
        raise ParameterError(f"Resolution.h_bulk = {cfg.resolution.h_bulk:g} a gives "
                             f"{per:.1f} elements per shear wavelength at W = {W_max:g} "
                             f"(need >= {MIN_ELEMENTS_PER_WAVELENGTH:g}): set h_bulk <= "
                             f"{h:.3g}, lower W, or pass --force")
    return per


class DeviceModel:
    """Harmonic problems of a device and of its reference, ready to be swept.

    Args:
        cfg: device configuration.
        polarization: ``"sh"`` or ``"inplane"``.
        comm: MPI communicator.
        cache: mesh cache folder.
        reference: also build the reference model (needed for T).
        force: line-source amplitude.
        low_memory: one matrix in memory at a time: the device and the reference are
            solved one after the other, each solve assembling, factoring and freeing its
            own A(omega), and a mode solve's K and M are freed after it
            (:class:`~pncdolfinx.solvers.harmonic.HarmonicProblem`'s ``low_memory``). For
            the models whose two problems do not fit side by side (the P3 model of
            Fig. 11); the same results, slower per frequency. A sweep
            (:func:`compute_spectrum`) solves its frequencies in batches
            (:meth:`evaluate_many`): the device at all of them, then the reference, each
            analysed once a batch.
    """

    def __init__(self, cfg: DeviceConfig, polarization: str, *, comm=None, cache=None,
                 reference: bool = True, force: float = 1.0, low_memory: bool = False):
        from mpi4py import MPI

        self.cfg, self.polarization, self.force = cfg, polarization, force
        self.comm = comm or MPI.COMM_WORLD
        self.low_memory = bool(low_memory)
        self.device = harmonic_problem(cfg, device_layout(cfg), polarization, comm=self.comm,
                                       cache=cache, force=force, low_memory=low_memory)
        self.mesh = self.device.dm
        self.reference = None
        self.norm_port = family_of(cfg).norm_port
        if reference:
            self.reference = reference_problem(cfg, polarization, comm=self.comm, cache=cache,
                                               force=force, low_memory=low_memory)
            self.ref_mesh = self.reference.dm

    def free(self) -> None:
        """Free the matrices and factors of the device and the reference (collective).

        The model stays usable (the next solve assembles and factors again). A run that
        solves one model after another calls it before building the next: a P3 model's
        factors are about 12 GB a rank on the paper's in-plane devices.
        """
        self.device.free_operators()
        if self.reference is not None:
            self.reference.free_operators()

    @property
    def dofs(self) -> int:
        """Global number of dofs of the device model."""
        im = self.device.V.dofmap.index_map
        return int(im.size_global * self.device.V.dofmap.index_map_bs)

    def modes(self, W_target: float, *, nev: int = 4) -> list:
        """Complex-frequency modes of the device near W (cavity modes first).

        A mode's ``fraction`` is its energy share in all the device's cavities.
        """
        from pncdolfinx.solvers.modes import complex_modes

        try:
            found = complex_modes(self.device, W_target, nev=nev)
        finally:
            if self.low_memory:  # (K and M, assembled for the mode solve alone)
                self.device.free_operators()
        return with_parity(found, device_layout(self.cfg), self.polarization)

    def evaluate(self, W: float) -> dict[str, float]:
        """Fluxes, cavity energy and output amplitude of device (and reference) at W.

        Returns a dict with ``phi_in``, ``phi_out`` (line fluxes), ``E`` (Sigma_out
        average), ``cavity_energy`` (int |u|^2 over the cavity cell), ``u_out`` (complex
        field at the centre of Gamma_out, as ``u_out_re``/``u_out_im``) and the same
        with suffix ``_ref`` for the reference model.
        """
        om = float(omega_hat_from_W(W))
        out = {"W": float(W)}
        u = self.device.solve(om)
        out.update(measure(self.device, u, om, ""))
        if self.reference is not None:
            ur = self.reference.solve(om)
            out.update(measure(self.reference, ur, om, "_ref", output=self.norm_port))
            self.last_reference_field = ur
        self.last_field = u
        return out

    def evaluate_many(self, Ws, *, devices: dict | None = None, on_device=None):
        """:meth:`evaluate` at each of ``Ws``, yielded in order (a generator).

        With ``low_memory`` (and a reference): the device at every frequency first, then
        the reference at every frequency, each within its problem's
        :meth:`~pncdolfinx.solvers.harmonic.HarmonicProblem.held` block, so that each
        model's assembly pattern and symbolic analysis are made once a batch, not once a
        frequency; one matrix is in memory at a time, as before. Otherwise the frequencies
        one by one.

        Args:
            Ws: the frequencies.
            devices: ``{W: device half}``: the device's part of a point (``W`` and the
                quantities without the ``_ref`` suffix) solved before, for example by a
                run that was killed before its reference solves; not solved again.
            on_device: called with each device half as it is solved (low memory), so
                that a caller can record it.

        ``last_field`` is the device field of the last frequency solved.
        """
        Ws = [float(W) for W in Ws]
        if not self.low_memory or self.reference is None:
            for W in Ws:
                yield self.evaluate(W)
            return
        halves = dict(devices or {})
        with self.device.held():
            for W in Ws:
                if W in halves:
                    continue
                om = float(omega_hat_from_W(W))
                u = self.device.solve(om)
                halves[W] = {"W": W, **measure(self.device, u, om, "")}
                self.last_field = u
                if on_device is not None:
                    on_device(halves[W])
        with self.reference.held():
            for W in Ws:
                om = float(omega_hat_from_W(W))
                ur = self.reference.solve(om)
                self.last_reference_field = ur
                yield {**halves[W], **measure(self.reference, ur, om, "_ref",
                                              output=self.norm_port)}


def harmonic_problem(cfg: DeviceConfig, layout, polarization: str, *, comm, cache=None,
                     force: float = 1.0, low_memory: bool = False):
    """Mesh ``layout`` at the resolution of ``cfg`` and set up its harmonic problem."""
    from pncdolfinx.meshing import create_mesh
    from pncdolfinx.solvers.harmonic import HarmonicProblem

    dm = create_mesh(layout, cfg.resolution, comm, cache=cache)
    return HarmonicProblem(dm, polarization=polarization, lam_hat=cfg.material.lam_hat,
                           pml=cfg.pml, degree=cfg.resolution.degree, force=force,
                           low_memory=low_memory)


def reference_problem(cfg: DeviceConfig, polarization: str, *, comm, cache=None,
                      force: float = 1.0, low_memory: bool = False):
    """Harmonic problem of the normalization model.

    That is the reference device (every design cell a normal lattice cell), or the family's
    incident-power model.
    """
    layout, _ = normalization_layout(cfg)
    return harmonic_problem(cfg, layout, polarization, comm=comm, cache=cache, force=force,
                            low_memory=low_memory)


def measure(hp, u, om: float, suffix: str = "", *, output: str | None = None
            ) -> dict[str, float]:
    """Port powers, E, output amplitude (and cavity energy) of a solved field ``u``.

    Keys: ``P_<port>`` (flux through each port's line along its normal), ``E_<port>``
    (mean flux over its Sigma region), ``phi_in`` (the input port's power), ``phi_out`` and
    ``E`` (of the output port: ``output``, else the layout's objective), ``u_out_re``,
    ``u_out_im`` (field at the middle of the output line) and, when the mesh has cavity
    groups, ``cavity_energy`` (int |u|^2 over all cavities); each with ``suffix`` appended.
    """
    from pncdolfinx.solvers.modes import cavity_groups
    from pncdolfinx.solvers.sampling import sample

    layout = hp.dm.layout
    out: dict[str, float] = {}
    for p in layout.ports:
        out[f"P_{p.name}"] = hp.line_flux(u, om, p.line, p.normal)
        if p.region is not None:
            out[f"E_{p.name}"] = hp.area_flux(u, om, p.region, p.normal)
    port = layout.port(output) if output else layout.output_port
    inp = layout.input_port
    seg = dict(layout.lines)[port.line]
    val = sample(u, np.array([[0.5 * (seg.x0 + seg.x1), 0.5 * (seg.y0 + seg.y1)]]))[0]
    out.update({"phi_in": out[f"P_{inp.name}"] if inp else float("nan"),
                "phi_out": out[f"P_{port.name}"],
                "E": out.get(f"E_{port.name}", float("nan")),
                "u_out_re": float(val[0, 0].real), "u_out_im": float(val[0, 0].imag)})
    cavities = cavity_groups(hp)
    if cavities:
        out["cavity_energy"] = sum(hp.cell_energy(u, c) for c in cavities)
    return {k + suffix: v for k, v in out.items()}


@dataclass
class PowerBalance:
    """Where the power of one solve goes (time averages, non-dimensional).

    ``source`` is the power the line load injects; ``pml`` the power absorbed in the PMLs
    (equal to ``source`` for any discrete solution of the lossless device); ``boundary``
    the outward flux through the pieces of the physical region's boundary (``<side>:<k>``
    the end of guide k, ``<side>`` a side no guide crosses), so ``source = sum(boundary)``
    up to the discretisation error of the fluxes; ``ports`` the power through each port's line along
    its normal.
    """

    source: float
    pml: float
    boundary: dict[str, float]
    ports: dict[str, float]

    @property
    def guides(self) -> float:
        """Power leaving through the guides' ends (the boundary's guide crossings)."""
        return sum(v for k, v in self.boundary.items() if ":" in k)

    @property
    def radiated(self) -> float:
        """Power leaving through sides no guide crosses (leakage, tiny in a gap)."""
        return sum(v for k, v in self.boundary.items() if ":" not in k)

    @property
    def error(self) -> float:
        """|source - (guides + radiated)| / source: the balance's relative error."""
        return abs(self.source - self.guides - self.radiated) / abs(self.source)

    def to_dict(self) -> dict:
        """JSON-ready dict, with the derived totals."""
        return {"source": self.source, "pml": self.pml, "boundary": self.boundary,
                "ports": self.ports, "guides": self.guides, "radiated": self.radiated,
                "error": self.error}


def power_balance(hp, u, omega: float, force: float = 1.0) -> PowerBalance:
    """The :class:`PowerBalance` of a solved field ``u`` of the harmonic problem ``hp``."""
    ports = {p.name: hp.line_flux(u, omega, p.line, p.normal) for p in hp.dm.layout.ports}
    return PowerBalance(hp.source_power(u, omega, force), hp.pml_absorption(u, omega),
                        hp.boundary_fluxes(u, omega), ports)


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
    seconds_per_frequency: float = 0.0  # of the frequencies this run solved (0: none)
    intensity: np.ndarray | None = None
    q_estimates: list[dict] = field(default_factory=list)
    R: np.ndarray | None = None
    poles: list[dict] = field(default_factory=list)
    modes: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    resumed: int = 0  # frequencies taken from an earlier run's points.jsonl, not solved

    def to_dict(self) -> dict:
        """JSON-ready dict (the layout of ``spectrum.json``)."""
        return {"polarization": self.polarization, "W": self.W.tolist(), "T": self.T.tolist(),
                "ratio": self.ratio.tolist(), "E": self.E.tolist(), "points": self.points,
                "resonances": [r.to_dict() for r in self.resonances], "dofs": self.dofs,
                "cavity_intensity": (self.intensity.tolist() if self.intensity is not None
                                     else None),
                "q_estimates": self.q_estimates,
                "seconds_per_frequency": self.seconds_per_frequency,
                "resumed": self.resumed,
                "R": self.R.tolist() if self.R is not None else None,
                "poles": self.poles,
                "modes": self.modes,
                "warnings": self.warnings,
                "definitions": {"T": "Phi_out(device) / Phi_out(reference lattice cell)",
                                "R": "1 - Phi_in(device) / Phi_in(reference): the power "
                                     "reflected back through the input port",
                                "ratio": "Phi_out / Phi_in (the paper's in-run ratio)",
                                "E": "area average of <P_x> over Sigma_out (Eq. 5)"}}

    def headline_W(self) -> float:
        """The frequency worth picturing: the deepest dip, else the highest peak.

        Without resonances, the middle of the sampled range.
        """
        dips = [r for r in self.resonances if r.kind == "dip"]
        peaks = [r for r in self.resonances if r.kind == "peak"]
        if dips:
            return float(min(dips, key=lambda r: r.T0).W0)
        if peaks:
            return float(max(peaks, key=lambda r: r.T0).W0)
        return float(0.5 * (self.W.min() + self.W.max()))

    def save(self, path: str | Path) -> Path:
        """Write ``spectrum.json``."""
        path = Path(path)
        return write_json(path, self.to_dict())


def _assemble(points: list[dict], polarization: str, sweep: Sweep, dofs: int,
              seconds: float, *, estimates: bool = True) -> Spectrum:
    pts = sorted(points, key=lambda p: p["W"])
    W = np.array([p["W"] for p in pts])
    ratio = np.array([p["phi_out"] / p["phi_in"] if p["phi_in"] else np.nan for p in pts])
    T = np.array([p["phi_out"] / p["phi_out_ref"] if p.get("phi_out_ref") else np.nan
                  for p in pts])
    E = np.array([p["E"] for p in pts])
    # the net flux through Gamma_in is incident minus reflected power (forward and backward
    # guided modes carry power independently), and the reference reflects nothing
    R = np.array([1.0 - p["phi_in"] / p["phi_in_ref"] if p.get("phi_in_ref") else np.nan
                  for p in pts])
    curve = T if np.isfinite(T).all() else ratio
    res = find_resonances(W, curve, prominence=sweep.prominence)
    intensity = None
    if pts and "cavity_energy" in pts[0]:
        intensity = np.array([p["cavity_energy"] for p in pts])
    spec = Spectrum(polarization, W, T, ratio, E, pts, res, dofs, seconds, intensity,
                    R=R if np.isfinite(R).any() else None)
    if estimates:  # Fano and rational fits: only for the spectrum that is returned
        spec.q_estimates = [_spectral_estimates(spec, r, curve) for r in res]
    return spec


#: T above 1 by more than this is not a transmission (energy conservation: T <= 1 + the
#: flux lines' discretization error, below 1% on every device family, docs/devices.md).
T_EXCESS = 0.05


def excess_transmission(W: np.ndarray, T: np.ndarray, tol: float = T_EXCESS) -> str | None:
    """A warning when T exceeds 1 + ``tol`` somewhere, naming where; else ``None``.

    T normalizes the output by the reference guide's. Where the reference carries almost
    nothing (outside its guided band, or a reference guide with a stop band), the ratio is
    meaningless, and energy conservation is the check that says so.
    """
    W, T = np.asarray(W, dtype=float), np.asarray(T, dtype=float)
    bad = np.isfinite(T) & (T > 1.0 + tol)
    if not bad.any():
        return None
    k = int(np.argmax(np.where(bad, T, -np.inf)))
    return (f"T exceeds 1 at {int(bad.sum())} of {len(T)} frequencies in "
            f"[{W[bad].min():.7f}, {W[bad].max():.7f}] (T = {T[k]:.4g} at W = {W[k]:.7f}): "
            "the reference guide carries little power there (outside its guided band?), "
            "so T is not a transmission; narrow the range")


def _spectral_estimates(spec: Spectrum, r: Resonance, curve: np.ndarray) -> dict:
    """Q of one resonance three spectral ways: FWHM, Fano fit, rational (AAA) poles.

    Plus the FWHM-based Q of the cavity intensity peak when the device has a cavity.
    """
    from pncdolfinx.analysis.fano import fit_fano
    from pncdolfinx.analysis.rational import aaa, resonances_from_poles

    out: dict = {"W0": r.W0, "fwhm": {"W0": r.W0, "Q": r.Q}}
    width = max(r.fwhm, 1e-12)
    win = (spec.W > r.W0 - 6 * width) & (spec.W < r.W0 + 6 * width)
    if win.sum() >= 6:
        try:
            f = fit_fano(spec.W[win], curve[win], W0=r.W0, gamma=width)
            out["fano"] = f.to_dict()
        except (ValueError, RuntimeError) as e:
            out["fano"] = {"error": str(e)}
    pts = [p for p, w in zip(spec.points, win, strict=True) if w]
    if len(pts) >= 4 and "u_out_re_ref" in pts[0]:
        Ws, t = _amplitude(pts)
        approx = aaa(Ws, t, tol=1e-10, max_terms=min(12, len(Ws) - 1))
        found = resonances_from_poles(approx.poles(), Ws.min(), Ws.max())
        if found:
            w0, q = min(found, key=lambda x: abs(x[0] - r.W0))
            out["rational"] = {"W0": w0, "Q": q, "terms": len(approx.support)}
    if spec.intensity is not None and win.sum() >= 5:
        # this line's own peak of the cavity energy: looked for in its window, scaled to
        # the window's largest (a sharper mode's far higher peak elsewhere in the sweep
        # would hide it), and taken only within one linewidth of the line, else none
        inten = spec.intensity[win]
        peaks = [x for x in find_resonances(spec.W[win], inten / inten.max(), prominence=0.2)
                 if x.kind == "peak" and abs(x.W0 - r.W0) <= width]
        if peaks:
            p = min(peaks, key=lambda x: abs(x.W0 - r.W0))
            out["intensity"] = {"W0": p.W0, "Q": p.Q, "samples_in_fwhm": p.samples_in_fwhm}
    return out


def reestimate(data: dict, min_samples: int = 5) -> dict:
    """A saved ``spectrum.json`` dict with its resonances' spectral Q estimates derived again.

    No solving: the FWHM, Fano, rational and intensity estimates come from the saved samples
    (as :func:`_spectral_estimates` derives them now); each resonance's eigenfrequency
    estimate, and its pole of the whole sweep's fit with its own-pole verdict where the
    sampler gave one, are kept, and the agreement is judged again. For spectra saved
    before an estimate's definition changed. A dict without the samples the estimates come
    from (an older or reduced ``spectrum.json``) is returned as it is.
    """
    from pncdolfinx.analysis.spectra import Resonance

    needed = ("points", "T", "ratio", "E", "polarization", "resonances", "q_estimates")
    if any(k not in data for k in needed):
        return data
    pts = sorted(data["points"], key=lambda p: p["W"])
    W = np.array([p["W"] for p in pts])
    T, ratio = np.asarray(data["T"], dtype=float), np.asarray(data["ratio"], dtype=float)
    curve = T if np.isfinite(T).all() else ratio
    inten = data.get("cavity_intensity")
    spec = Spectrum(data["polarization"], W, T, ratio, np.asarray(data["E"], dtype=float),
                    pts, [Resonance(**r) for r in data["resonances"]],
                    intensity=None if inten is None else np.asarray(inten, dtype=float))
    out = []
    for r, old in zip(spec.resonances, data["q_estimates"], strict=True):
        est = _spectral_estimates(spec, r, curve)
        kept = ("eigen", "own_pole", "rational") if "own_pole" in old else ("eigen",)
        est.update({k: old[k] for k in kept if k in old})  # (the whole sweep's pole fit)
        est["agreement"] = q_agreement(est, r, min_samples)
        out.append(est)
    return {**data, "q_estimates": out}


def eigen_estimates(model, spec: Spectrum, *, nev: int = 4, known=()) -> None:
    """Add the complex-eigenfrequency Q of each resonance to ``spec.q_estimates``.

    Args:
        model: a model with ``modes(W, nev=...)`` (a :class:`DeviceModel` or a glued
            device of the optimizer).
        spec: the spectrum whose resonances get their estimate.
        nev: eigenpairs per resonance.
        known: modes computed before (the sampler's seeds); one within ten linewidths of a
            resonance is used without a new eigensolve.
    """
    from pncdolfinx.solvers.modes import ModeNotFoundError

    for i, (est, r) in enumerate(zip(spec.q_estimates, spec.resonances, strict=True)):
        width = 10 * max(r.fwhm, 1e-9)
        modes = [m for m in known if abs(m.W.real - r.W0) < width]
        if not modes:
            try:
                modes = model.modes(r.W0, nev=nev)
            except ModeNotFoundError as e:
                est["eigen"] = {"error": str(e)}
                continue
        # a cavity mode belongs to the line nearest to it: two modes of one cavity can lie
        # within ten linewidths of each other, and the maximum between their dips is no
        # mode's line
        near = [m for m in modes if abs(m.W.real - r.W0) < width and m.fraction >= 0.1]
        mine = [m for m in near if _owner(m.W.real, spec.resonances) == i]
        if near and not mine:
            est["eigen"] = {"error": "no cavity mode of its own (the nearest belongs to "
                                     "another line)"}
            continue
        m = min(mine or modes, key=lambda m: abs(m.W.real - r.W0))
        est["eigen"] = {"W0": m.W.real, "Q": m.Q, "cavity_fraction": m.fraction}


def _new_mode(m, among) -> bool:
    """``m`` is not one of ``among`` found again (within 1e-3 of its linewidth)."""
    return all(abs(m.W.real - o.W.real) > 1e-3 * m.W.real / m.Q for o in among)


def eigen_seeds(model, sweep: Sweep, resonances, *, nev: int = 4,
                min_fraction: float = 0.1, too_sharp: list | None = None,
                searched: list | None = None, announce=None) -> list:
    """Cavity modes in the sweep's window: where the sampler must look, seen or not.

    The complex eigenfrequencies about the window's centre, about ``sweep.eigen_targets``
    and about every resonance found so far; a mode in the window with at least
    ``min_fraction`` of its energy in the cavity and Q below ``sweep.max_q`` is a resonance
    of the spectrum, however narrow.

    Cavity modes in the window whose Q exceeds ``sweep.max_q`` are not seeds; they are
    appended to ``too_sharp`` (when given), so that the caller can say so.

    ``searched`` (when given): centres searched before, skipped (within 5% of the window);
    the centres searched now are appended to it, and passed to ``announce`` (when given and
    there are any) before the search.

    Returns:
        The modes (each once), by frequency.
    """
    from pncdolfinx.solvers.modes import ModeNotFoundError

    span = sweep.W_max - sweep.W_min
    done = [] if searched is None else searched
    targets = [t for t in (0.5 * (sweep.W_min + sweep.W_max), *sweep.eigen_targets)
               if all(abs(t - o) > 0.05 * span for o in done)]
    for r in resonances:
        if all(abs(r.W0 - t) > 0.05 * span for t in [*done, *targets]):
            targets.append(r.W0)
    done.extend(targets)
    if targets and announce is not None:
        announce(targets)

    found = []
    for t in targets:
        try:
            modes = model.modes(t, nev=nev)
        except ModeNotFoundError:
            continue
        for m in modes:
            if not (sweep.W_min <= m.W.real <= sweep.W_max and m.fraction >= min_fraction):
                continue
            if m.Q > sweep.max_q:
                if too_sharp is not None and _new_mode(m, too_sharp):
                    too_sharp.append(m)
            elif _new_mode(m, found):
                found.append(m)
    if too_sharp is not None:
        too_sharp.sort(key=lambda m: m.W.real)
    return sorted(found, key=lambda m: m.W.real)


def _poles(points: list[dict], sweep: Sweep):
    """Poles of the complex transmission amplitude u_out / u_out(reference) in the window."""
    from pncdolfinx.analysis.poles import fit_poles

    pts = [p for p in points if "u_out_re_ref" in p]
    if len(pts) < 6:
        return []
    return fit_poles(*_amplitude(pts), sweep.W_min, sweep.W_max, max_q=sweep.max_q)


def _owner(W0: float, resonances) -> int:
    """Index of the resonance (line of T) nearest to a pole or mode at W0."""
    return int(np.argmin([abs(r.W0 - W0) for r in resonances]))


def _pole_estimates(spec: Spectrum, poles: list) -> None:
    """Give each line of T the pole of the global AAA fit that belongs to it.

    The fit of the whole sweep separates overlapping resonances, which a fit around one
    line cannot: its pole replaces the local ``rational`` estimate. A line that owns no
    pole while the fit has poles (the maximum between two close dips) is marked
    ``own_pole = False``.
    """
    if not poles or not spec.resonances:
        return
    for i, est in enumerate(spec.q_estimates):
        mine = [p for p in poles if _owner(p.W0, spec.resonances) == i]
        if not mine:
            est["own_pole"] = False
            est["rational"] = {"error": "no pole of the whole-sweep fit belongs to this line"}
            continue
        r = spec.resonances[i]
        p = min(mine, key=lambda p: abs(p.W0 - r.W0))
        est["own_pole"] = True
        est["rational"] = {"W0": p.W0, "Q": p.Q, "strength": p.strength,
                           "samples_in_fwhm": p.samples_in_fwhm, "fit": "whole sweep"}


def _mode_poles(modes, W) -> list[Pole]:
    """Complex eigenfrequencies as poles, with the samples of W in their FWHM."""
    W = np.asarray(W, dtype=float)
    return [Pole(m.W.real, m.Q, float("nan"),
                 int(np.sum(np.abs(W - m.W.real) <= 0.5 * m.W.real / m.Q))) for m in modes]


def _amplitude(pts: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies and complex transmission amplitudes u_out / u_out(reference)."""
    W = np.array([p["W"] for p in pts])
    t = np.array([complex(p["u_out_re"], p["u_out_im"])
                  / complex(p["u_out_re_ref"], p["u_out_im_ref"]) for p in pts])
    return W, t


def model_key(cfg: DeviceConfig, polarization: str, force: float = 1.0) -> str:
    """What a solved point or mode depends on: the model (not the sweep's range)."""
    blob = json.dumps({"layout": device_layout(cfg).key(), "material": asdict(cfg.material),
                       "pml": asdict(cfg.pml), "resolution": asdict(cfg.resolution),
                       "polarization": polarization, "force": force},
                      sort_keys=True, default=float)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _run_key(cfg: DeviceConfig, sweep: Sweep) -> str:
    return model_key(cfg, sweep.polarization, sweep.force)


def _digest(key: str, name: str, value) -> str:
    body = json.dumps({"key": key, name: value}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(body.encode()).hexdigest()[:16]


def _append_record(path: Path | None, key: str, name: str, value) -> None:
    """Append a keyed, checksummed record (read back by :func:`_load_records`); rank 0 only."""
    if path is not None:
        with path.open("a") as f:
            f.write(json.dumps({"key": key, name: value,
                                "sha256": _digest(key, name, value)}) + "\n")


def _same_W(W: float, other: float) -> bool:
    """Whether two frequencies are one on resume (:data:`RESUME_TOL`)."""
    return abs(W - other) <= RESUME_TOL * abs(W)


def _load_records(path: Path | None, key: str, name: str,
                  damaged: list | None = None) -> list[tuple[int, object]]:
    """The ``name`` entries of this key's records in a ``.jsonl`` file, with their lines.

    A last line cut by a crash is removed from the file, so the next record starts on a
    line of its own. A record that is not JSON, is not a keyed record or does not match its
    checksum is damaged: it is left out, and its line number (1-based) is appended to
    ``damaged`` (when given). Records of other keys (other models) are skipped.
    """
    if path is None or not path.exists():
        return []
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as fh:
            fh.truncate(data.rfind(b"\n") + 1)
        data = data[: data.rfind(b"\n") + 1]
    bad = [] if damaged is None else damaged
    out = []
    for i, line in enumerate(data.decode("utf-8", errors="replace").splitlines(), start=1):
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            bad.append(i)
            continue
        if not (isinstance(rec, dict) and isinstance(rec.get("key"), str)):
            bad.append(i)
            continue
        if rec["key"] != key:
            continue
        digest = rec.get("sha256")  # absent in records of earlier versions
        if name not in rec or (digest is not None and digest != _digest(key, name, rec[name])):
            bad.append(i)
            continue
        out.append((i, rec[name]))
    return out


def _load_points(path: Path | None, key: str, damaged: list | None = None) -> list[dict]:
    """The solved points of this run in ``points.jsonl``.

    A record that is damaged (:func:`_load_records`) or lacks its frequency is left out
    (its line appended to ``damaged``): its frequency is solved again.
    """
    bad = [] if damaged is None else damaged
    out = []
    for i, p in _load_records(path, key, "point", bad):
        if isinstance(p, dict) and isinstance(p.get("W"), float):
            out.append(p)
        else:
            bad.append(i)
    bad.sort()
    return out


def _damage_warning(path: Path, lines: list[int], what: str) -> str:
    shown = ", ".join(str(i) for i in lines[:10]) + (", ..." if len(lines) > 10 else "")
    return (f"warning: {path}: {len(lines)} damaged record(s) left out (line(s) {shown}): "
            f"{what} solved again")


_MODE_FIELDS = ("W_real", "W_imag", "omega_real", "omega_imag", "Q", "fraction")


def _valid_mode_record(rec) -> bool:
    if not (isinstance(rec, dict) and isinstance(rec.get("W_target"), float)
            and isinstance(rec.get("nev"), int)):
        return False
    if isinstance(rec.get("error"), str):
        return True
    modes = rec.get("modes")
    return isinstance(modes, list) and all(
        isinstance(m, dict) and all(isinstance(m.get(f), float) for f in _MODE_FIELDS)
        and isinstance(m.get("parity", 0.0), float) for m in modes)


class ModeRecord:
    """A model's ``modes`` whose results are kept in ``modes.jsonl``, for resumed sweeps.

    A mode solve of a large model costs as much as several frequencies of its sweep (10 min
    on Fig. 11's P3 model): a sweep resumed after a crash takes the complex
    eigenfrequencies, Q and cavity fractions of the solves it made before from the record
    instead of solving again. Modes taken from the record of an earlier run have no field
    (``u`` is None); the sweep uses none. A search that found no mode is kept too (and
    raises again).

    Args:
        model: anything with ``comm`` and ``modes(W, nev=...)``.
        path: the ``.jsonl`` record (None: nothing kept).
        key: the model's :func:`model_key`; records of other keys are ignored.
        progress: callback ``progress(message)`` for the warning about damaged records
            (left out: their searches are made again).
    """

    def __init__(self, model, path: str | Path | None, key: str, *, progress=None):
        self.model, self.key = model, key
        self.comm = model.comm
        self.path = Path(path) if path is not None else None
        recs, bad = [], []
        if self.comm.rank == 0:
            for i, r in _load_records(self.path, key, "modes", bad):
                if _valid_mode_record(r):
                    recs.append(r)
                else:
                    bad.append(i)
            bad.sort()
        self._records, bad = self.comm.bcast((recs, bad), root=0)
        if bad and progress is not None:
            progress(_damage_warning(self.path, bad, "their mode searches are"))
        self._live: dict[int, list] = {}  # this run's own searches (by record), with fields
        self.solved = 0  # mode solves made (not taken from the record)

    def _find(self, W: float, nev: int) -> int | None:
        for i, r in enumerate(self._records):  # (a search about the same centre: RESUME_TOL)
            if r["nev"] == nev and _same_W(W, r["W_target"]):
                return i
        return None

    def modes(self, W_target: float, *, nev: int = 4) -> list:
        """``model.modes(W_target, nev=nev)``, from the record when it holds that search."""
        from pncdolfinx.solvers.modes import Mode, ModeNotFoundError

        W_target, nev = float(W_target), int(nev)
        i = self._find(W_target, nev)
        if i in self._live:
            return list(self._live[i])
        if i is None:
            found = None
            try:
                found = self.model.modes(W_target, nev=nev)
                rec = {"modes": [{f: float(v) for f, v in m.to_dict().items()}
                                 for m in found]}
            except ModeNotFoundError as e:
                rec = {"error": str(e)}
            rec = self.comm.bcast({"W_target": W_target, "nev": nev, **rec}, root=0)
            self._records.append(rec)
            self.solved += 1
            if self.comm.rank == 0:
                _append_record(self.path, self.key, "modes", rec)
            if found is not None:
                self._live[len(self._records) - 1] = found
                return list(found)
        else:
            rec = self._records[i]
        if "error" in rec:
            raise ModeNotFoundError(rec["error"])
        return [Mode(omega=complex(d["omega_real"], d["omega_imag"]),
                     W=complex(d["W_real"], d["W_imag"]), Q=d["Q"], fraction=d["fraction"],
                     u=None, parity=d.get("parity")) for d in rec["modes"]]


def compute_spectrum(cfg: DeviceConfig, sweep: Sweep, *, comm=None, cache=None,
                     outdir: str | Path | None = None, progress=None,
                     model: DeviceModel | None = None, extra_W=()) -> Spectrum:
    """Uniform sweep plus adaptive refinement of every resonance.

    Args:
        cfg: the device.
        sweep: range, refinement and budget.
        comm: MPI communicator.
        cache: mesh cache folder.
        outdir: folder for ``points.jsonl``, ``modes.jsonl`` and ``halves.jsonl``
            (resumable records of the solved frequencies, the mode searches and the device
            halves of low-memory batches).
        progress: optional callback ``progress(message)``.
        model: a prebuilt :class:`DeviceModel` (else one is built), or any object with its
            ``comm``, ``dofs`` and ``evaluate(W)`` (e.g. a
            :class:`~pncdolfinx.optimize.condensed.GluedDevice`).
        extra_W: frequencies added to the initial sweep, e.g. a ladder around the target of
            an optimized cavity, whose resonance can be far narrower than the sweep's step.

    Returns:
        The :class:`Spectrum`.
    """
    model = model or DeviceModel(cfg, sweep.polarization, comm=comm, cache=cache,
                                 force=sweep.force)
    comm = model.comm
    key = _run_key(cfg, sweep)
    record = Path(outdir) / "points.jsonl" if outdir is not None else None
    # its mode solves too: one of a large model costs several frequencies' solves
    searcher = (ModeRecord(model, record.with_name("modes.jsonl") if record else None, key,
                           progress=progress) if hasattr(model, "modes") else None)
    damaged: list[int] = []
    points = _load_points(record, key, damaged) if comm.rank == 0 else []
    points, damaged = comm.bcast((points, damaged), root=0)
    if damaged and progress:
        progress(_damage_warning(record, damaged, "their frequencies are"))
    # a point depends on the model only (the key), but this spectrum is the sweep's range:
    # points of another run's range in the same folder are kept on file, not used here
    solved: list[float] = []

    def is_done(W: float) -> bool:
        return any(_same_W(W, s) for s in solved)

    kept = []
    for p in points:  # one of two records a last digit apart (a point solved again)
        if sweep.W_min * (1 - RESUME_TOL) <= p["W"] <= sweep.W_max * (1 + RESUME_TOL) \
                and not is_done(p["W"]):
            kept.append(p)
            solved.append(p["W"])
    points = kept
    resumed = len(points)
    if points and progress:
        progress(f"resuming: {len(points)} frequencies already solved")
    timings: list[float] = []

    # the device halves of a low-memory batch, recorded until their references are solved
    halves_path = record.with_name("halves.jsonl") if record is not None else None
    bad_halves: list[int] = []
    halves = ([h for _, h in _load_records(halves_path, key, "device", bad_halves)
               if isinstance(h, dict) and isinstance(h.get("W"), float)]
              if comm.rank == 0 and hasattr(model, "evaluate_many") else [])
    halves, bad_halves = comm.bcast((halves, bad_halves), root=0)
    if bad_halves and progress:
        progress(_damage_warning(halves_path, bad_halves, "their device solves are"))

    def run(Ws) -> None:
        todo: list[float] = []
        for W in map(float, Ws):
            if not is_done(W) and not any(_same_W(W, x) for x in todo):
                todo.append(W)
        todo = todo[: max(0, sweep.max_solves - len(points))]
        if not todo:
            return
        known = {}  # device halves of a killed batch: their frequencies are the halves'
        for i, W in enumerate(todo):
            h = next((h for h in halves if _same_W(W, h["W"])), None)
            if h is not None:
                todo[i] = h["W"]
                known[h["W"]] = h
        clock, spent = [time.perf_counter()], {}

        def on_device(h: dict) -> None:
            now = time.perf_counter()
            spent[h["W"]], clock[0] = now - clock[0], now
            halves.append(h)
            if comm.rank == 0:
                _append_record(halves_path, key, "device", h)
            if progress:
                progress(f"      device {len(spent)}/{len(todo) - len(known)} of the batch: "
                         f"W = {h['W']:.7f}  ({spent[h['W']]:.1f} s; the references after)")

        if hasattr(model, "evaluate_many"):
            solutions = model.evaluate_many(todo, devices=known, on_device=on_device)
        else:
            solutions = (model.evaluate(W) for W in todo)
        try:
            for p in solutions:  # (to its end: the generator frees its held matrices)
                W = p["W"]
                now = time.perf_counter()
                timings.append(now - clock[0] + spent.pop(W, 0.0))
                clock[0] = now
                points.append(p)
                solved.append(W)
                if comm.rank == 0:
                    _append_record(record, key, "point", p)
                if progress:
                    t = (p["phi_out"] / p["phi_out_ref"] if p.get("phi_out_ref")
                         else float("nan"))
                    progress(f"[{len(points):3d}/{sweep.max_solves}] W = {W:.7f}  "
                             f"T = {t:.4f}  Phi_out/Phi_in = {p['phi_out'] / p['phi_in']:.4f}  "
                             f"({timings[-1]:.1f} s)")
        finally:
            solutions.close()

    extra = np.asarray(extra_W, dtype=float).ravel()
    run(np.unique(np.concatenate([np.linspace(sweep.W_min, sweep.W_max, sweep.n_points),
                                  extra[(extra >= sweep.W_min) & (extra <= sweep.W_max)]])))
    def refine() -> None:
        while len(points) < sweep.max_solves:
            spec = _assemble(points, sweep.polarization, sweep, model.dofs, 0.0,
                             estimates=False)
            new = refinement_points(spec.W, spec.resonances,
                                    min_samples=sweep.min_fwhm_samples, max_q=sweep.max_q)
            if not len(new):
                # |T| shows nothing more to resolve: the poles of the complex output
                # amplitude find the resonances it does not show (a narrow one beside or
                # inside a broad one); a pole on a resonance the |T| analysis resolved
                # needs nothing more
                seen = [r for r in spec.resonances
                        if r.samples_in_fwhm >= sweep.min_fwhm_samples]
                poles = [p for p in _poles(points, sweep)
                         if not any(abs(p.W0 - r.W0) < max(r.fwhm, p.fwhm) for r in seen)]
                poles += _mode_poles(modes, spec.W)
                new = pole_points(spec.W, poles, min_samples=sweep.min_fwhm_samples)
                new = new[(new >= sweep.W_min) & (new <= sweep.W_max)]
            new = new[(new > 0)]
            if not len(new) or all(is_done(float(w)) for w in new):
                return
            run(new)

    modes: list = []  # the cavity modes in the window, once computed
    too_sharp: list = []  # cavity modes in the window above max_q (reported, not sampled)
    searched: list[float] = []  # the centres of the eigen searches so far

    def seed() -> bool:
        """Cavity modes about the centres not searched yet; sample the new ones first.

        The complex eigenfrequencies show the resonances no sample has come near yet. Their
        points go before the |T| refinement's, the narrowest first: the refinement finds a
        broad line by itself, and would otherwise spend the budget on it (the Fig. 13 sweep:
        all 30 solves on a Q 4e3 line, none in the FWHM of a Q 3e5 one beside it).
        """
        spec = _assemble(points, sweep.polarization, sweep, model.dofs, 0.0, estimates=False)
        fresh = [m for m in eigen_seeds(searcher, sweep, spec.resonances, too_sharp=too_sharp,
                                        searched=searched, announce=announce)
                 if _new_mode(m, modes)]
        modes.extend(fresh)
        modes.sort(key=lambda m: m.W.real)
        if progress:
            for m in fresh:
                progress(f"  cavity mode W = {m.W.real:.7f}, Q = {m.Q:.4g}, "
                         f"{100 * m.fraction:.0f}% of its energy in the cavity")
        for m in sorted(fresh, key=lambda m: -m.Q):
            W = [p["W"] for p in points]  # with the points of the sharper modes before it
            new = pole_points(W, _mode_poles([m], W), min_samples=sweep.min_fwhm_samples)
            run(new[(new >= sweep.W_min) & (new <= sweep.W_max)])
        return bool(fresh)

    def announce(centres) -> None:
        if progress:
            progress("complex eigenfrequencies in the window (seeds for the sampler) "
                     f"about {', '.join(f'{t:.7f}' for t in centres)}")

    if sweep.eigen and hasattr(model, "modes"):
        seed()
        refine()
        if seed():  # about resonances the refinement found away from the first centres
            refine()
        if progress:
            for m in too_sharp:
                progress(f"warning: cavity mode at W = {m.W.real:.7f} has Q = {m.Q:.4g}, "
                         f"above max_q = {sweep.max_q:g}: it is not resolved and the "
                         "spectrum shows no line there; raise [spectrum] max_q to resolve it")
    else:
        refine()
    seconds = float(np.mean(timings)) if timings else 0.0
    spec = _assemble(points, sweep.polarization, sweep, model.dofs, seconds)
    spec.resumed = resumed
    poles = _poles(points, sweep)
    spec.poles = [p.to_dict(sweep.min_fwhm_samples) for p in poles]
    _pole_estimates(spec, poles)
    for p in spec.poles:
        if not p["resolved"] and progress:
            progress(f"unresolved resonance: pole at W0 = {p['W0']:.7f}, Q = {p['Q']:.4g} "
                     f"has {p['samples_in_fwhm']} samples in its FWHM (budget of "
                     f"{sweep.max_solves} spent): raise max_solves or narrow the range")
    spec.modes = [{**m.to_dict(), **p.to_dict(sweep.min_fwhm_samples)}
                  for m, p in zip(modes, _mode_poles(modes, spec.W), strict=True)]
    spec.modes += [{**m.to_dict(), **p.to_dict(sweep.min_fwhm_samples), "resolved": False,
                    "above_max_q": True}
                   for m, p in zip(too_sharp, _mode_poles(too_sharp, spec.W), strict=True)]
    for p in spec.modes:
        if not p["resolved"] and not p.get("above_max_q") and progress:
            progress(f"unresolved resonance: cavity mode at W0 = {p['W0']:.7f}, Q = "
                     f"{p['Q']:.4g} has {p['samples_in_fwhm']} samples in its FWHM: raise "
                     "max_solves or narrow the range")
    if sweep.eigen and spec.resonances and hasattr(model, "modes"):
        if progress:
            progress(f"complex eigenfrequencies near {len(spec.resonances)} resonance(s)")
        eigen_estimates(searcher, spec, known=modes)
    for r, est in zip(spec.resonances, spec.q_estimates, strict=True):
        est["agreement"] = q_agreement(est, r, sweep.min_fwhm_samples)
    excess = excess_transmission(spec.W, spec.T)
    if excess:
        spec.warnings.append(excess)
        if progress:
            progress(f"warning: {excess}")
    return spec


POLE_TOL = 0.05  # how far a line's FWHM may depart from its pole before it is not its Q


def pole_spread(qs: dict) -> float | None:
    """Relative spread of a line's FWHM Q and its poles' (``rational``, ``eigen``) Q.

    ``qs`` maps estimate names to Q values (absent or None: not estimated). ``None`` when
    there is no FWHM or nothing to compare it with.
    """
    core = [qs[k] for k in ("fwhm", "rational", "eigen") if qs.get(k)]
    return max(core) / min(core) - 1 if qs.get("fwhm") and len(core) > 1 else None


def q_agreement(est: dict, r: Resonance, min_samples: int, tol: float = 0.2,
                pole_tol: float = POLE_TOL) -> dict:
    """Do the Q estimates of one resonance agree? Which one to trust, why.

    Flagged when the five estimates spread by more than ``tol``, or when the FWHM of the
    line departs by more than ``pole_tol`` from its pole (rational fit or eigenfrequency):
    the line shape is then distorted, e.g. by a neighbouring resonance, and its width is
    not its Q. Trusted, in order: the complex eigenfrequency (no sampling involved), the
    rational fit's pole (it separates overlapping resonances) when the samples resolve it,
    the FWHM when at least ``min_samples`` lie in it.
    """
    qs = {k: est[k]["Q"] for k in ("fwhm", "fano", "rational", "intensity", "eigen")
          if isinstance(est.get(k), dict) and "Q" in est[k] and est[k]["Q"] > 0}
    spread = max(qs.values()) / min(qs.values()) - 1 if len(qs) > 1 else 0.0
    width = pole_spread(qs) or 0.0
    if est.get("own_pole") is False:
        return {"spread": spread, "flag": True, "trust": "none", "Q": None,
                "why": "no pole of its own: an interference extremum between neighbouring "
                       "resonances (their poles carry the Q)"}
    if "eigen" in qs:
        trust, why = "eigen", "the complex eigenfrequency of the model needs no sampling"
    elif "rational" in qs and r.samples_in_fwhm >= min_samples:
        trust, why = "rational", ("the pole of the complex amplitude separates overlapping "
                                  "resonances")
    elif r.samples_in_fwhm >= min_samples:
        trust, why = "fwhm", "its half-maximum crossings are sampled"
    else:
        trust, why = "none", (f"only {r.samples_in_fwhm} samples in the FWHM: the line is "
                              "unresolved")
    return {"spread": spread, "pole_spread": width,
            "flag": spread > tol or width > pole_tol or trust == "none",
            "trust": trust, "why": why, "Q": qs.get(trust) if trust != "none" else None}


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

    from pncdolfinx.solvers.sampling import sample

    comm = comm or MPI.COMM_WORLD
    if cfg.device != "drop_filter":
        from pncdolfinx.validation import ParameterError

        raise ParameterError(f"--check-pml measures the straight guide of a drop filter; "
                             f"device = {cfg.device!r} (check its input arm as a drop_filter)")
    hp = reference_problem(cfg, polarization, comm=comm, cache=cache)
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
