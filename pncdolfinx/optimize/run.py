"""The optimization driver: GA on rank 0, candidates evaluated by groups of ranks.

``mpiexec -n P pnc optimize CONFIG`` splits the world communicator into groups of
``ranks_per_group`` ranks; every group holds its own evaluator and evaluates a share of
each generation's new candidates concurrently, its leader appending every finished
evaluation to ``evaluations-<group>.jsonl``. World rank 0 owns the GA: it asks for
candidates, skips those whose filtered design is already known (elites, duplicates, and
everything in the logs of an interrupted run), tells the fitnesses and writes the
checkpoint atomically after every generation. ``--resume`` continues from the checkpoint
with the same result as an uninterrupted run; a kill loses only the evaluations in flight.

The two-step scheme of the paper is two stages: N x N for ``generations``, then the best
design refined to 2N x 2N seeds a run of ``refine_generations``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from pncdolfinx.atomic import write_json
from pncdolfinx.geometry.design import decode, encode, gene_count
from pncdolfinx.optimize.checkpoint import (
    CheckpointError,
    EvaluationLog,
    load_checkpoint,
    save_checkpoint,
)
from pncdolfinx.optimize.ga import GAOptions, GeneticAlgorithm, refine_genes
from pncdolfinx.validation import ParameterError, check_count, is_finite
from pncdolfinx.validation import check as _check

_finite = is_finite

__all__ = ["Optimization", "OptimizationResult", "evaluator_factory", "make_evaluator",
           "run_key", "run_optimization"]


@dataclass(frozen=True)
class Optimization:
    """The ``[optimize]`` table: target, pixel grid, GA settings (the paper's defaults).

    Args:
        polarization: ``"sh"`` or ``"inplane"``.
        W: target normalized frequency.
        N: pixels per side of the first stage (30 in the paper).
        generations: generations of the first stage (1000 in the paper).
        refine_generations: generations of the 2N x 2N stage (2000; 0 skips it).
        e_star: minimum solid width in units of a (a/30).
        evaluator: ``"pixel"`` (default: the fixed device condensed onto the cavity
            boundary once per frequency, candidates assembled from precomputed pixel
            matrices on one structured 2N x 2N cavity mesh, no meshing), ``"condensed"``
            (the same condensation, each candidate's cavity meshed by gmsh) or ``"full"``
            (remesh and solve the whole device for every candidate).
        pixel_grid: pixels per side of the pixel evaluator's cavity mesh; 0 (default) is
            the finest stage's N (2N when ``refine_generations`` > 0). A multiple of it
            resolves the cavity finer than the design: each design pixel is split into
            (pixel_grid / N)^2 mesh squares, so one-pixel features are more than one
            element across (the in-plane cavity modes need it: Fig. 9a in
            ``docs/reproduction.md``), and the exterior's boundary conforms to it.
        ranks_per_group: MPI ranks that evaluate one candidate together.
        port: the output port whose Sigma region is measured (``""``: the device's objective
            port, e.g. ``out`` of the drop filter, ``drop`` of the raising filter).
        goal: ``"drop"`` (minimize E/E_ref, a drop filter) or ``"raise"`` (maximize it:
            the fitness is 1 - E/E_ref, a raising filter).
        q_min: 0 (default) for the paper's objective E/E_ref alone. A positive value makes
            the drop objective Q-aware: the transmission must also recover to 1/2 at
            W (1 -+ 1/(2 q_min)), which a dip on the target does when its Q >= q_min
            (:class:`~pncdolfinx.optimize.evaluate.SidebandEvaluator`; GA only).
        method: ``"ga"`` (default) or ``"adjoint"``: the density optimizer with MMA
            (:mod:`pncdolfinx.optimize.adjoint`) on the pixel evaluator, N x N variables
            on the grid of the ``grid()`` (2N when ``refine_generations`` > 0).
        iterations: adjoint iterations (MMA steps) in all.
        beta_max: final sharpness of the Heaviside projection (continuation 1, 2, 4, ...).
        filter_radius: density filter radius in units of a (2 e* by default).
        q_smooth: Q_s of the complex-frequency steps of the adjoint continuation, then
            the real frequency.
        start: the adjoint's initial density, uniform (1: the filled cell, whose defect
            mode is the starting resonance; 0.5: grey).
        binary_from: from this beta on (real frequency), every iterate's thresholded
            design is scored too, and the best feasible one is the result.
        polish_rounds: after the density run, at most this many exact single-orbit flips of
            the binary design (:mod:`pncdolfinx.optimize.polish`; 0: none).
        polish_q: the Q_s levels of the polish (complex frequencies), then the real one.
        population, crossover, mutation, adaptive, elitism, selection, tournament_size,
        crossover_kind, unique, seed: the GA options (:class:`GAOptions`); ``unique``
            compares designs by their filtered pixels, the evaluation cache's key.
    """

    polarization: str = "sh"
    W: float = 0.6263142
    N: int = 30
    generations: int = 1000
    refine_generations: int = 2000
    e_star: float = 1 / 30
    evaluator: str = "pixel"
    pixel_grid: int = 0
    ranks_per_group: int = 1
    port: str = ""
    goal: str = "drop"
    q_min: float = 0.0
    method: str = "ga"
    iterations: int = 400
    beta_max: float = 256.0
    filter_radius: float = 1 / 15
    q_smooth: tuple = (30.0, 100.0, 1e3, 1e4)
    start: float = 1.0
    binary_from: float = 16.0
    polish_rounds: int = 100
    polish_q: tuple = (1e3, 1e4)
    population: int = 20
    crossover: float = 0.9
    mutation: float = 0.02
    adaptive: bool = True
    elitism: int = 1
    selection: str = "tournament"
    tournament_size: int = 2
    crossover_kind: str = "two_point"
    unique: bool = True
    seed: int = 0

    def __post_init__(self):
        _check("Optimization", "polarization", self.polarization,
               self.polarization in ("sh", "inplane"), "choose 'sh' or 'inplane'")
        _check("Optimization", "W", self.W, _finite(self.W) and self.W > 0,
               "must lie in (0, inf)")
        _check("Optimization", "N", self.N, isinstance(self.N, int) and self.N >= 2
               and self.N % 2 == 0, "pixels per side must be an even integer >= 2")
        check_count("Optimization", "generations", self.generations, minimum=1)
        check_count("Optimization", "refine_generations", self.refine_generations)
        _check("Optimization", "e_star", self.e_star, _finite(self.e_star)
               and 0 < self.e_star < 0.5, "minimum width must lie in (0, a/2)")
        _check("Optimization", "evaluator", self.evaluator,
               self.evaluator in ("pixel", "condensed", "full"),
               "choose 'pixel', 'condensed' or 'full'")
        finest = max(N for N, _ in self.stages())
        _check("Optimization", "pixel_grid", self.pixel_grid,
               isinstance(self.pixel_grid, int) and not isinstance(self.pixel_grid, bool)
               and self.pixel_grid >= 0 and (self.pixel_grid == 0 or (
                   self.pixel_grid % finest == 0 and self.pixel_grid % 2 == 0)),
               f"0 (the finest stage's N = {finest}) or an even multiple of {finest}")
        _check("Optimization", "pixel_grid", self.pixel_grid,
               not self.pixel_grid or self.evaluator == "pixel",
               "a finer pixel grid is for the pixel evaluator")
        check_count("Optimization", "ranks_per_group", self.ranks_per_group, minimum=1)
        check_count("Optimization", "seed", self.seed)
        _check("Optimization", "ranks_per_group", self.ranks_per_group,
               self.evaluator == "full" or self.ranks_per_group == 1,
               "the pixel and condensed evaluators run on one rank per group")
        _check("Optimization", "port", self.port, isinstance(self.port, str),
               "must be a port name (a string)")
        _check("Optimization", "goal", self.goal, self.goal in ("drop", "raise"),
               "choose 'drop' (minimize E/E_ref) or 'raise' (maximize it)")
        _check("Optimization", "method", self.method, self.method in ("ga", "adjoint"),
               "choose 'ga' or 'adjoint'")
        _check("Optimization", "q_min", self.q_min, _finite(self.q_min)
               and (self.q_min == 0 or 10 <= self.q_min <= 1e9),
               "0 (the paper's objective) or a quality factor in [10, 1e9]")
        _check("Optimization", "q_min", self.q_min, not self.q_min
               or (self.goal == "drop" and self.method == "ga"),
               "the sideband objective is for drop filters optimized by the GA")
        check_count("Optimization", "iterations", self.iterations, minimum=1)
        _check("Optimization", "beta_max", self.beta_max, _finite(self.beta_max)
               and 1 <= self.beta_max <= 1024, "must lie in [1, 1024]")
        _check("Optimization", "filter_radius", self.filter_radius,
               _finite(self.filter_radius) and 0 < self.filter_radius < 0.5,
               "must lie in (0, a/2)")
        _check("Optimization", "q_smooth", self.q_smooth,
               isinstance(self.q_smooth, (tuple, list))
               and all(_finite(q) and q > 0 for q in self.q_smooth),
               "must be a list of positive quality factors")
        _check("Optimization", "method", self.method,
               self.method == "ga" or self.evaluator == "pixel",
               "the adjoint optimizer runs on the pixel evaluator")
        _check("Optimization", "start", self.start, _finite(self.start)
               and 0 <= self.start <= 1, "must lie in [0, 1]")
        check_count("Optimization", "polish_rounds", self.polish_rounds)
        _check("Optimization", "polish_q", self.polish_q,
               isinstance(self.polish_q, (tuple, list))
               and all(_finite(q) and q > 0 for q in self.polish_q),
               "must be a list of positive quality factors")
        object.__setattr__(self, "q_smooth", tuple(float(q) for q in self.q_smooth))
        object.__setattr__(self, "polish_q", tuple(float(q) for q in self.polish_q))
        self.ga_options(0)  # validates the GA fields

    def ga_options(self, stage: int) -> GAOptions:
        """GA options of a stage (the second stage uses seed + 1)."""
        names = {f.name for f in fields(GAOptions)}
        kw = {k: v for k, v in asdict(self).items() if k in names}
        kw["generations"] = self.generations if stage == 0 else self.refine_generations
        kw["seed"] = self.seed + stage
        return GAOptions(**kw)

    def grid(self) -> int:
        """Pixels per side of the cavity mesh: ``pixel_grid``, else the finest stage's N."""
        return self.pixel_grid or max(N for N, _ in self.stages())

    def stages(self) -> list[tuple[int, int]]:
        """(N, generations) of each stage."""
        out = [(self.N, self.generations)]
        if self.refine_generations:
            out.append((2 * self.N, self.refine_generations))
        return out


@dataclass
class OptimizationResult:
    """Best design and history of a run."""

    best_design: np.ndarray
    best_fitness: float
    history: list[dict]
    evaluations: int

    def to_dict(self) -> dict:
        """JSON-ready summary."""
        return {"best_fitness": self.best_fitness, "evaluations": self.evaluations,
                "N": int(self.best_design.shape[0]), "history": self.history}


_EXTENDS = ("generations", "refine_generations", "iterations", "polish_rounds")


def run_key(cfg, opt: Optimization) -> str:
    """Key of an optimization run: the device (without its design) and the settings.

    A checkpoint written under another key is refused by ``--resume``. The generation
    and iteration counts are left out: raising them extends a run.
    """
    import dataclasses
    import hashlib

    blank = dataclasses.replace(cfg, cavity=dataclasses.replace(cfg.cavity, design=None))
    # what only extends a run may change on --resume: more generations, more iterations
    settings = {k: v for k, v in asdict(opt).items() if k not in _EXTENDS}
    if not opt.q_min:  # runs from before the option keep their key
        del settings["q_min"]
    del settings["pixel_grid"]  # the grid it gives is the key's "grid" below
    settings["grid"] = opt.grid()  # the pixel grid does depend on whether a stage 2 follows
    blob = json.dumps({"cfg": {k: str(v) for k, v in dataclasses.asdict(blank).items()},
                       "opt": settings}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def make_evaluator(cfg, opt: Optimization, comm, N: int, *, cache=None, world=None,
                   condense: bool = True, progress=None):
    """The evaluator that ``opt.evaluator`` names, for the design cell at N x N.

    The pixel evaluator meshes the cell on the finest grid of all stages (2N when the GA
    refines), so every stage is scored on one discretisation.

    ``world``: the communicator of all evaluation groups (``comm`` is this group's). Given,
    the groups share the condensations of the target and its sidebands: group k builds
    the k-th ones (each written to the cache), then every group reads the others' from the
    cache, so the set-up costs one condensation per group instead of all of them on every
    group.

    ``condense=False`` (the pixel and condensed evaluators): the exterior without its
    condensation, for :meth:`~pncdolfinx.optimize.condensed.CondensedEvaluator.glued_device`
    only (minutes less set-up when the condensation is not cached).

    ``progress``: called with a line as each of this group's frequencies is set up (the
    condensations take minutes each when not cached).
    """
    import dataclasses

    from pncdolfinx.optimize.condensed import CondensedEvaluator
    from pncdolfinx.optimize.evaluate import FullEvaluator
    from pncdolfinx.optimize.pixels import PixelEvaluator

    c = dataclasses.replace(cfg, cavity=dataclasses.replace(cfg.cavity, N=N, design=None))
    kw = dict(comm=comm, cache=cache, e_star=opt.e_star, port=opt.port, goal=opt.goal)
    if opt.evaluator == "pixel":
        kw["grid"] = opt.grid()
        cls = PixelEvaluator
    else:
        cls = CondensedEvaluator if opt.evaluator == "condensed" else FullEvaluator
    if not condense:
        if opt.evaluator == "full":
            raise ParameterError("the full evaluator has no exterior to glue a cavity to "
                                 "(condense=False is for the pixel and condensed evaluators)")
        kw["condense"] = False
    freqs = [opt.W]
    if opt.q_min:
        from pncdolfinx.optimize.evaluate import SidebandEvaluator, sideband_frequencies

        freqs += list(sideband_frequencies(opt.W, opt.q_min))
    built = _shared_setup(lambda W: cls(c, opt.polarization, W, **kw), freqs, comm, world,
                          shared=opt.evaluator != "full", progress=progress)
    if not opt.q_min:
        return built[0]
    return SidebandEvaluator(built[0], built[1:], q_min=opt.q_min)


def _shared_setup(build, freqs: list[float], group, world, *, shared: bool,
                  progress=None) -> list:
    """``build(W)`` for every W, the condensations shared out among the evaluation groups.

    With several groups on ``world``, group k first builds the frequencies k, k + n, ...
    (their condensations go to the cache), all groups wait for each other, and then build
    the rest, which read the cache. An error in any group's share is raised on every rank
    (no rank is left waiting). ``progress`` (called on every rank; it prints where it
    chooses) hears of each frequency this group sets up, as it is done.
    """

    def timed(i: int, W: float, share: str = ""):
        t0 = time.perf_counter()
        ev = build(W)
        if progress:
            how = {True: ", its condensation read from the cache",
                   False: ", its condensation made"}.get(_cached(ev), "")
            progress(f"  W = {W:.7g} ({'target' if i == 0 else 'sideband'}, {i + 1} of "
                     f"{len(freqs)}{share}) set up in {time.perf_counter() - t0:.0f} s{how}")
        return ev

    n_groups = world.size // group.size if (shared and world is not None) else 1
    if n_groups <= 1:
        return [timed(i, W) for i, W in enumerate(freqs)]
    color = world.rank // group.size
    built: dict[int, object] = {}
    error = None
    try:
        for i, W in enumerate(freqs):
            if i % n_groups == color:
                built[i] = timed(i, W, f"; group {color + 1} of {n_groups}'s share")
    except Exception as e:  # re-raised below, once the other groups know
        error = e
    errors = world.allgather(None if error is None else
                             (isinstance(error, ParameterError), str(error)))
    if error is not None:
        raise error
    first = next((e for e in errors if e is not None), None)
    if first is not None:  # the same message on every rank, bad input still a clean error
        bad_input, msg = first
        raise ParameterError(msg) if bad_input else RuntimeError(
            f"another evaluation group failed to set up its condensations: {msg}")
    # which of its share each group found in the cache: the rest were condensed just now
    fresh = {i for owned in world.allgather({i: _cached(b) for i, b in built.items()})
             for i, cached in owned.items() if cached is False}
    out = []
    for i, W in enumerate(freqs):
        if i in built:
            out.append(built[i])
            continue
        ev = timed(i, W)
        if i in fresh and isinstance(getattr(ev, "precompute_info", None), dict):
            ev.precompute_info["other_group"] = True  # (read from the cache another group wrote)
        out.append(ev)
    return out


def _cached(evaluator) -> bool | None:
    """Whether the evaluator's condensation came from the cache (``None``: it has none)."""
    info = getattr(evaluator, "precompute_info", None)
    return bool(info.get("cached")) if isinstance(info, dict) else None


def evaluator_factory(cache=None, world=None, progress=None):
    """The ``evaluator_factory`` of :func:`run_optimization` that ``pnc optimize`` uses.

    ``world``: all ranks of the run, whose groups then share the condensations out
    (:func:`make_evaluator`). ``progress``: told as each frequency is set up.
    """

    def factory(cfg, opt: Optimization, group, N: int):
        return make_evaluator(cfg, opt, group, N, cache=cache, world=world,
                              progress=progress)

    return factory


def _write_history(out: Path, stage: int, N: int, history, timing, previous) -> None:
    """``history.json``: this stage's GA history and timings, and the completed stages."""
    write_json(out / "history.json", {"stage": stage, "N": N, "history": history,
                                      "timing": timing, "previous": previous})


def _split(comm, ranks_per_group: int):
    if comm.size % ranks_per_group:
        raise ParameterError(f"{comm.size} MPI ranks cannot be split into groups of "
                             f"Optimization.ranks_per_group = {ranks_per_group}")
    color = comm.rank // ranks_per_group
    return comm.Split(color, comm.rank), color, comm.size // ranks_per_group


def _setup_note(evaluator) -> str:
    """How the evaluator's condensations were made, for the progress line.

    Each was condensed by this group, by another evaluation group of this run (and read
    from the cache it wrote), or found in the cache from an earlier run. The sidebands'
    condensations count too; empty for an evaluator without any.
    """
    # a wrapper of the target and its sidebands hands its main's info on: count the parts
    parts = ([evaluator.main, *getattr(evaluator, "sides", [])] if hasattr(evaluator, "main")
             else [evaluator])
    info = [p.precompute_info for p in parts if hasattr(p, "precompute_info")]
    if not info:
        return ""
    other = sum(bool(i.get("cached")) and bool(i.get("other_group")) for i in info)
    earlier = sum(bool(i.get("cached")) for i in info) - other
    said = [f"{len(info) - other - earlier} made here"]
    if other:
        said.append(f"{other} by another evaluation group")
    said.append(f"{earlier} from the cache")
    return f" ({len(info)} condensation(s): {', '.join(said)})"


def run_optimization(cfg, opt: Optimization, *, comm, outdir, evaluator_factory,
                     resume: bool = False, config_key: str = "", progress=None,
                     stop_after: int | None = None) -> OptimizationResult:
    """Run (or resume) the staged GA.

    Args:
        cfg: the device configuration.
        opt: the optimization settings.
        comm: world communicator.
        outdir: output folder (checkpoint, evaluation logs, history).
        evaluator_factory: ``factory(cfg, opt, group_comm, N)`` returning an object with
            ``prepare(design) -> (filtered, key, violation)`` and
            ``evaluate(design) -> Evaluation``.
        resume: continue from ``outdir/checkpoint.json``.
        config_key: identifies the configuration; a checkpoint of another one is refused.
        progress: callback ``progress(message)`` (rank 0).
        stop_after: stop after this many generations in this call (tests, time budgets).

    Returns:
        The result (meaningful on rank 0; other ranks get the same broadcast values).
    """
    from pncdolfinx.optimize.evaluate import DesignFilter

    out = Path(outdir)
    group, color, n_groups = _split(comm, opt.ranks_per_group)
    ckpt = out / "checkpoint.json"
    state = None
    if comm.rank == 0:
        if resume:
            if not ckpt.exists():
                state = CheckpointError(f"--resume: no checkpoint in {out}")
            else:
                try:
                    state = load_checkpoint(ckpt, config_key)
                except CheckpointError as e:
                    state = e
        elif ckpt.exists():
            state = CheckpointError(f"{out} already holds a run (checkpoint.json): use "
                                    "--resume to continue it or choose another output folder")
    state = comm.bcast(state, root=0)
    if isinstance(state, CheckpointError):
        raise state
    stage0 = state["extra"]["stage"] if state else 0
    # completed stages and per-generation timings: not GA state, kept beside it
    previous = list(state["extra"].get("previous", [])) if state else []
    timing: list[dict] = []
    known: dict[str, dict] = {}
    if comm.rank == 0:
        for path in sorted(out.glob("evaluations-*.jsonl")):
            cached = EvaluationLog(path)
            known.update(cached.load())
            if cached.damaged and progress:
                lines = ", ".join(map(str, cached.damaged[:10]))
                more = ", ..." if len(cached.damaged) > 10 else ""
                progress(f"warning: {path}: {len(cached.damaged)} damaged line(s) left out "
                         f"(line {lines}{more}); those designs are evaluated again")
    log = EvaluationLog(out / f"evaluations-{color}.jsonl") if group.rank == 0 else None
    carry = None
    done_generations = 0
    ga = None
    t_start = time.perf_counter()
    for stage, (N, generations) in enumerate(opt.stages()):
        if stage < stage0:
            continue
        finished = (state is not None and state["extra"]["stage"] == stage
                    and state["ga"]["generation"] >= generations)
        if finished:
            # killed between stages, or after the last one (in the final spectra): this
            # stage only hands its best design on, which needs the design filter, not the
            # evaluator (minutes of set-up in plane)
            evaluator = DesignFilter(opt.e_star)
            if progress and comm.rank == 0:
                progress(f"stage {stage + 1} ({N}x{N}): complete in the checkpoint "
                         f"({generations} generations)")
        else:
            if progress and comm.rank == 0:
                progress(f"stage {stage + 1} ({N}x{N}): setting up the evaluator"
                         + (" at W and its two sidebands" if opt.q_min else "")
                         + " (reference solve, exterior, condensation: minutes when not "
                           "cached)")
            t_setup = time.perf_counter()
            evaluator = evaluator_factory(cfg, opt, group, N)
            if progress and comm.rank == 0:
                progress(f"stage {stage + 1} ({N}x{N}): evaluator ready in "
                         f"{time.perf_counter() - t_setup:.0f} s{_setup_note(evaluator)}")
        ga = None
        if comm.rank == 0:

            def design_key(genes, _N=N, _ev=evaluator):
                return _ev.prepare(decode(genes, _N))[1]  # the cache key: filtered design

            if state is not None and state["extra"]["stage"] == stage:
                # resume inside this stage
                ga = GeneticAlgorithm.from_state(state["ga"], key=design_key)
                timing = list(state["extra"].get("timing", []))
                state = None
            else:
                ga = GeneticAlgorithm(opt.ga_options(stage), key=design_key)
                seed = None if carry is None else refine_genes(carry, N // 2)
                ga.initial_population(gene_count(N), seed_genes=seed)
        while True:
            go = comm.bcast(ga.generation < generations if comm.rank == 0 else None, root=0)
            if not go or (stop_after is not None and done_generations >= stop_after):
                break
            t0 = time.perf_counter()
            jobs, keys, todo = None, None, None
            if comm.rank == 0:
                genes = ga.ask()
                designs = [decode(g, N) for g in genes]
                prepared = [evaluator.prepare(d) for d in designs]
                keys = [k for _, k, _ in prepared]
                todo, solve = {}, {}
                for (_, k, violation), d in zip(prepared, designs, strict=True):
                    if k not in known and k not in todo:
                        todo[k] = d
                        solve[k] = not violation
                # designs that will be solved first, so the round-robin below deals them
                # evenly; infeasible ones cost nothing (penalty only)
                jobs = sorted(todo.items(), key=lambda kd: not solve[kd[0]])
            jobs = comm.bcast(jobs, root=0)
            mine = [(k, d) for i, (k, d) in enumerate(jobs) if i % n_groups == color]
            results = {}
            for k, d in mine:
                ev = evaluator.evaluate(d)
                rec = {"fitness": ev.fitness, "diagnostics": ev.to_dict()}
                results[k] = rec
                if log is not None:
                    log.append(k, ev.fitness, ev.to_dict())
            gathered = comm.gather(results if group.rank == 0 else {}, root=0)
            if comm.rank == 0:
                for part in gathered:
                    known.update(part)
                fit = [known[k]["fitness"] for k in keys]
                feas = [bool((known[k].get("diagnostics") or {}).get("feasible", True))
                        for k in keys]
                entry = ga.tell(fit, feas)
                dt = time.perf_counter() - t0
                rate = len(jobs) / dt if dt > 0 else float("inf")
                timing.append({"generation": entry["generation"], "new_evaluations": len(jobs),
                               "seconds": dt, "evaluations_per_second": rate})
                best_genes, _ = ga.best()
                save_checkpoint(ckpt, ga, config_key, {
                    "stage": stage, "N": N,
                    "best_genes": "".join(map(str, best_genes.tolist())),
                    "timing": timing, "previous": previous})
                _write_history(out, stage, N, ga.history, timing, previous)
                left = generations - ga.generation
                if progress:
                    best_s = "n/a" if entry["best"] is None else f"{entry['best']:.5g}"
                    mean_s = "n/a" if entry["mean"] is None else f"{entry['mean']:.4g}"
                    progress(f"stage {stage + 1} ({N}x{N}) generation {ga.generation}/"
                             f"{generations}: best {best_s}  mean {mean_s}  feasible "
                             f"{100 * (entry['feasible_fraction'] or 0):.0f}%  "
                             f"{len(jobs)} new evaluations, {rate:.2f}/s, ETA "
                             f"{left * dt / 60:.1f} min")
            done_generations += 1
        if comm.rank == 0:
            # the next, refined stage is seeded with the design that was evaluated: the
            # filtered one (refining the raw genes would turn the isolated pixels the
            # filter removed into 2 x 2 islands that violate the finer minimum width)
            best_genes, _ = ga.best()
            carry = encode(evaluator.prepare(decode(best_genes, N))[0])
            if ga.generation >= generations and stage + 1 < len(opt.stages()):
                previous.append({"stage": stage, "N": N, "history": ga.history,
                                 "timing": timing})
                timing = []
        if stop_after is not None and done_generations >= stop_after:
            break
    result = None
    if comm.rank == 0:
        if not (out / "history.json").exists():  # a finished run resumed from its
            # checkpoint alone, in another folder: no generation ran here to write it
            _write_history(out, stage, N, ga.history, timing, previous)
        genes, best = ga.best()
        N = math.isqrt(8 * len(genes) + 1) - 1  # genes = m(m+1)/2, N = 2m
        # the design that was evaluated: the filtered one (islands removed, voids filled)
        total = int(ga.n_evaluations) + sum(p["history"][-1]["n_evaluations"]
                                            for p in previous if p["history"])
        result = OptimizationResult(evaluator.prepare(decode(genes, N))[0], float(best),
                                    ga.history, total)
        if progress:
            progress(f"best fitness {best:.5g} after {total} evaluations (all stages) in "
                     f"{time.perf_counter() - t_start:.1f} s")
    group.Free()
    return comm.bcast(result, root=0)
