"""Candidate evaluation: pixel design -> fitness and diagnostics, behind one interface.

Pipeline (the paper's Sec. II): design -> abuttal filter -> minimum-width check
(e >= e* = a/30) -> remesh the device with this cavity (gmsh) -> harmonic solve at the
target frequency -> fitness. The fitness is the paper's objective E(W) (Eq. 5, the mean
Poynting flux over Sigma_out) divided by its value for the reference device (a normal
lattice cell in place of the cavity): 1 means the cavity does nothing, 0 a perfect drop.
Infeasible designs (minimum width violated) are not solved: they get 2 + 10 x (violating
pixel fraction), worse than any feasible design and proportional to the violation. A
design that gmsh or the solver cannot handle gets a penalty of 3 and the reason in its
diagnostics, never a crash. Results are cached by the filtered design.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from pncdolfinx.geometry.devices import device_layout
from pncdolfinx.optimize.checkpoint import design_key
from pncdolfinx.optimize.filters import abuttal_filter, min_width_pixels, min_width_violation
from pncdolfinx.params import Cavity, DeviceConfig, ParameterError, omega_hat_from_W

__all__ = ["INFEASIBLE_BASE", "Evaluation", "Evaluator", "FullEvaluator", "SidebandEvaluator",
           "objective_port", "sideband_frequencies", "with_design"]


def with_design(cfg: DeviceConfig, design) -> DeviceConfig:
    """``cfg`` with the design cell's pixels replaced (N from the design)."""
    from dataclasses import replace

    design = np.asarray(design)
    return replace(cfg, cavity=Cavity(N=design.shape[0], H=cfg.cavity.H,
                                      column=cfg.cavity.column, design=design))

INFEASIBLE_BASE = 2.0
FAILED_FITNESS = 3.0


@dataclass
class Evaluation:
    """Fitness of one candidate and what it took."""

    fitness: float
    feasible: bool
    E: float = float("nan")
    violation: int = 0
    key: str = ""
    seconds: dict = field(default_factory=dict)
    error: str = ""
    sidebands: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return asdict(self)


def objective_port(layout, port: str = ""):
    """The port whose Sigma region the objective averages (``port``, else the objective's)."""
    p = layout.port(port) if port else layout.output_port
    if p is None or p.region is None:
        raise ParameterError(f"{layout.name}: port {port or '(objective)'!r} has no Sigma "
                             "region to measure; ports with one: "
                             + ", ".join(q.name for q in layout.ports if q.region))
    return p


#: Bump when the reference energy's definition changes (invalidates cached values).
_REFERENCE_FORMAT = 1


def model_key(layout, port, cfg: DeviceConfig, polarization: str, W: float, **extra) -> str:
    """Content hash of a cached solve's inputs (the mesh cache's precomputations).

    The model's geometry, the port it measures, the resolution, material and PML of
    ``cfg``, the polarization, W and ``extra`` (e.g. the entry's format).
    """
    import hashlib
    import json

    blob = json.dumps({"layout": layout.geometry_key(), "port": port.key(),
                       "res": asdict(cfg.resolution), "mat": asdict(cfg.material),
                       "pml": asdict(cfg.pml), "pol": polarization, "W": W, **extra},
                      sort_keys=True, default=float)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def reference_energy(cfg: DeviceConfig, polarization: str, W: float, *, comm, cache=None):
    """E(W) of the normalization model: the incident power's mean flux over its Sigma.

    For the drop filter the reference device (a normal lattice cell in place of the
    cavity) at ``sigma_out``; for any family, the Sigma region of its normalization port.
    The value is kept in the mesh cache (``reference-<key>.json``, keyed by the model's
    geometry, resolution, material, PML, polarization and W): a GA stage's evaluators at W
    and its sidebands, on every rank and every resume, solve the reference device once (on
    the in-plane locally resonant device, 2.4e6 dofs, about a minute each).
    """
    import json

    from pncdolfinx.atomic import write_json
    from pncdolfinx.geometry.devices import normalization_layout
    from pncdolfinx.meshing import cache_dir
    from pncdolfinx.spectrum import reference_problem

    layout, norm = normalization_layout(cfg)
    port = objective_port(layout, norm)
    key = model_key(layout, port, cfg, polarization, float(W), format=_REFERENCE_FORMAT)
    folder = cache_dir(cache)
    path = folder / f"reference-{key}.json"
    if path.exists():
        try:
            return float(json.loads(path.read_text())["E"])
        except (ValueError, KeyError, TypeError):
            pass  # a damaged entry: solve again and overwrite it
    omega = float(omega_hat_from_W(W))
    hp = reference_problem(cfg, polarization, comm=comm, cache=cache)
    E = hp.area_flux(hp.solve(omega), omega, port.region, port.normal)
    hp.free_operators()
    if not E > 0:
        raise ParameterError(f"the reference guide carries no power at W = {W} "
                             f"(E = {E:.3g}): is W on a guided branch?")
    if comm.rank == 0:  # atomic: evaluation groups may write the same entry at once
        folder.mkdir(parents=True, exist_ok=True)
        write_json(path, {"E": E, "W": float(W), "polarization": polarization}, indent=None)
    return E


def prepare_design(design, e_star: float) -> tuple[np.ndarray, str, int]:
    """Filtered design, its cache key and its minimum-width violation (every evaluator's)."""
    # fill single enclosed voids only: a cavity keeps voids of several sizes (a centre
    # hole and slots), which the filter's fill-all-but-the-largest mode would close
    filtered = abuttal_filter(design, fill_enclosed=False)
    e = min_width_pixels(filtered.shape[0], e_star)
    return filtered, design_key(filtered), min_width_violation(filtered, e)


class DesignFilter:
    """The evaluators' ``prepare`` alone: what a completed stage needs on ``--resume``."""

    def __init__(self, e_star: float):
        self.e_star = e_star

    def prepare(self, design) -> tuple[np.ndarray, str, int]:
        """As :meth:`Evaluator.prepare`."""
        return prepare_design(design, self.e_star)


class Evaluator:
    """Interface: ``evaluate(design) -> Evaluation``; subclasses implement ``_solve``."""

    def __init__(self, cfg: DeviceConfig, polarization: str, W: float, *, e_star: float = 1 / 30,
                 port: str = "", goal: str = "drop"):
        self.cfg, self.polarization, self.W = cfg, polarization, float(W)
        self.e_star = e_star
        self.port = objective_port(device_layout(cfg), port)
        if goal not in ("drop", "raise"):
            raise ParameterError(f"goal = {goal!r} must be 'drop' or 'raise'")
        self.goal = goal
        self.cache: dict[str, Evaluation] = {}

    def fitness(self, E: float) -> float:
        """Fitness of a feasible design from its E: E/E_ref (drop) or 1 - E/E_ref (raise)."""
        return E / self.E_ref if self.goal == "drop" else 1.0 - E / self.E_ref

    def prepare(self, design) -> tuple[np.ndarray, str, int]:
        """Filtered design, its cache key and its minimum-width violation."""
        return prepare_design(design, self.e_star)

    def evaluate(self, design) -> Evaluation:
        """Fitness of a design (from the cache when its filtered design was seen)."""
        t0 = time.perf_counter()
        filtered, key, violation = self.prepare(design)
        t_filter = time.perf_counter() - t0
        if key in self.cache:
            return self.cache[key]
        if violation:
            frac = violation / filtered.size
            ev = Evaluation(INFEASIBLE_BASE + 10.0 * frac, False, violation=violation, key=key,
                            seconds={"filter": t_filter})
        else:
            try:
                ev = self._solve(filtered, key)
            except (ParameterError, RuntimeError) as e:  # gmsh/MUMPS trouble: penalize
                ev = Evaluation(FAILED_FITNESS, False, key=key, error=str(e))
            ev.seconds["filter"] = t_filter
        self.cache[key] = ev
        return ev

    def _solve(self, design: np.ndarray, key: str) -> Evaluation:
        raise NotImplementedError


class FullEvaluator(Evaluator):
    """Remesh the whole device for every candidate and solve it (the reference evaluator).

    Args:
        cfg: device configuration (its cavity's N and H are used; the design is replaced).
        polarization: ``"sh"`` or ``"inplane"``.
        W: target normalized frequency.
        comm: communicator of the group that evaluates (meshing on its rank 0).
        cache: mesh cache folder for the reference model (candidate meshes go to a scratch
            folder and are deleted once read).
        e_star: minimum solid width in units of a.
    """

    def __init__(self, cfg: DeviceConfig, polarization: str, W: float, *, comm=None,
                 cache=None, e_star: float = 1 / 30, port: str = "", goal: str = "drop"):
        super().__init__(cfg, polarization, W, e_star=e_star, port=port, goal=goal)
        from mpi4py import MPI

        self.comm = comm or MPI.COMM_SELF
        self.mesh_cache = cache
        # candidate meshes are used once: keep them out of the cache, in a scratch folder
        import tempfile

        scratch = tempfile.mkdtemp(prefix="pnc-candidates-") if self.comm.rank == 0 else None
        self.scratch = self.comm.bcast(scratch, root=0)
        self.omega = float(omega_hat_from_W(W))
        self.E_ref = reference_energy(cfg, polarization, W, comm=self.comm, cache=cache)

    def _solve(self, design: np.ndarray, key: str) -> Evaluation:

        from pncdolfinx.meshing import create_mesh
        from pncdolfinx.solvers.harmonic import HarmonicProblem

        cfg = with_design(self.cfg, design)
        t0 = time.perf_counter()
        dm = create_mesh(device_layout(cfg), cfg.resolution, self.comm, cache=self.scratch)
        self.comm.barrier()
        if self.comm.rank == 0:  # read by every rank already: drop the file
            dm.path.unlink(missing_ok=True)
            dm.path.with_suffix(".json").unlink(missing_ok=True)
        t1 = time.perf_counter()
        hp = HarmonicProblem(dm, polarization=self.polarization, lam_hat=cfg.material.lam_hat,
                             pml=cfg.pml, degree=cfg.resolution.degree)
        t2 = time.perf_counter()
        u = hp.solve(self.omega)
        E = hp.area_flux(u, self.omega, self.port.region, self.port.normal)
        t3 = time.perf_counter()
        return Evaluation(self.fitness(E), True, E=E, key=key,
                          seconds={"mesh": t1 - t0, "assemble": t2 - t1, "solve": t3 - t2})


def sideband_frequencies(W: float, q_min: float) -> tuple[float, float]:
    """W (1 -+ 1/(2 Q_min)): a Lorentzian dip centred on W with Q = Q_min is half deep there."""
    half = 0.5 / q_min
    return W * (1 - half), W * (1 + half)


class SidebandEvaluator:
    """A Q-aware drop objective: T at the target plus T's shortfall below 1/2 beside it.

    E(W) alone rewards a broad notch on the target as much as a narrow one. This objective
    also asks the transmission to recover to T >= 1/2 at the two side frequencies
    W (1 -+ 1/(2 Q_min)), which a Lorentzian dip on the target does exactly when its Q is at
    least Q_min:

        fitness = T(W) + mean over the sides of max(0, 1/2 - T(W_side)),

    so 0 is a full drop with Q >= Q_min, and the penalty lies in [0, 1/2]. The sides are
    solved only for candidates that already drop (T(W) < 1/2); the others get the largest
    penalty, 1/2. That keeps the order (those score at least 1, a candidate whose sides
    were solved less than 1) and most candidates cost one solve, not three.

    Args:
        main: the evaluator at the target W (its goal must be ``"drop"``).
        sides: the evaluators at the two side frequencies (same device and discretisation).
        q_min: the Q the sidebands ask for.
    """

    gate = 0.5

    def __init__(self, main: Evaluator, sides, *, q_min: float):
        if main.goal != "drop":
            raise ParameterError("Optimization.q_min applies to drop filters (goal = 'drop')")
        self.main, self.sides, self.q_min = main, list(sides), float(q_min)
        self.cache: dict[str, Evaluation] = {}

    def __getattr__(self, name):  # everything else (models, fields, E_ref) is the target's
        if name in ("main", "sides"):
            raise AttributeError(name)
        return getattr(self.main, name)

    def prepare(self, design) -> tuple[np.ndarray, str, int]:
        """As the target evaluator's (the same filter and minimum-width check)."""
        return self.main.prepare(design)

    def evaluate(self, design) -> Evaluation:
        """T(W) plus the sideband penalty; infeasible designs as the target evaluator's."""
        ev = self.main.evaluate(design)
        if ev.key in self.cache:
            return self.cache[ev.key]
        if not ev.feasible:
            out = ev
        else:
            seconds = dict(ev.seconds)
            if ev.fitness < self.gate:
                side = [s.evaluate(design) for s in self.sides]
                T = [s.fitness for s in side]
                seconds["sidebands"] = sum(s.seconds.get("solve", 0.0) for s in side)
                penalty = float(np.mean([max(0.0, 0.5 - t) for t in T]))
            else:
                T, penalty = [], 0.5
            out = Evaluation(ev.fitness + penalty, True, E=ev.E, key=ev.key, seconds=seconds,
                             sidebands=T)
        self.cache[ev.key] = out
        return out
