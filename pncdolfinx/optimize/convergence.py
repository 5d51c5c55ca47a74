"""Mesh convergence of an optimized cavity: its resonance on the optimizer's model and refined.

A resonance of Q ~ 1e5 is narrower than the discretization error of its frequency, so a
number from one mesh says little. :func:`converge` finds the cavity mode of the design on
each model (complex eigenfrequency), sweeps T around it and the target until the dip is
resolved, and reports W0, drop efficiency and Q on each, with the shift of W0 from the
optimizer's model in linewidths; the field at the optimizer's model's dip goes to
``field.*``. The models (:data:`MODELS`):

- ``optimizer``: the exterior glued to the pixel (or gmsh) cavity mesh the GA scored;
- ``remeshed``: the whole device meshed by gmsh at the configured resolution;
- ``p3``: the same mesh with cubic elements (p-refinement);
- ``h``: P2 on a finer mesh (h_bulk / sqrt 2, 3 elements across the ligaments, h/2 in the
  cavity);
- ``optimizer_sym``, ``remeshed_sym``, ``p3_sym``, ``h_sym``: the same four meshed as two
  mirror halves about the vertical line through the cavity (``[resolution] mirror``; the
  optimizer's pixel mesh of the cavity is mirror symmetric already, its exterior is
  mirrored), so that the modes are exactly even or odd: a near-degenerate pair of the
  cavity (one of each) is not mixed by the mesh, and each member's Q can converge.
"""

from __future__ import annotations

import gc
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from pncdolfinx.analysis.symmetry import parity_label
from pncdolfinx.atomic import write_json

__all__ = ["DEFAULT_MODELS", "GLUED", "MODELS", "REMESHED", "converge", "mirror_problem",
           "mirrored", "optimizer_model", "refined"]

MODELS = ("optimizer", "remeshed", "p3", "h", "optimizer_sym", "remeshed_sym", "p3_sym",
          "h_sym")

#: The models :func:`converge` runs by default (the mirrored ones are asked for by name).
DEFAULT_MODELS = MODELS[:4]

#: The models solved on the optimizer's glued model (one rank), not remeshed by gmsh.
GLUED = ("optimizer", "optimizer_sym")

#: The remeshed models (:func:`refined`).
REMESHED = tuple(m for m in MODELS if m not in GLUED)

#: Suffix of the models meshed as mirror halves.
SYM = "_sym"


def mirrored(cfg):
    """``cfg`` meshed as two mirror halves about its cavity (``[resolution] mirror``)."""
    return replace(cfg, resolution=replace(cfg.resolution, mirror=True))


def refined(cfg, model: str):
    """The device configuration of a remeshed model (``remeshed``, ``p3``, ``h``, ``*_sym``)."""
    if model.endswith(SYM) and model in REMESHED:
        return mirrored(refined(cfg, model.removesuffix(SYM)))
    res = cfg.resolution
    if model == "remeshed":
        return cfg
    if model == "p3":
        return replace(cfg, resolution=replace(res, degree=3))
    if model == "h":
        h_cav = res.cavity_size(cfg.cavity.N) / 2
        return replace(cfg, resolution=replace(
            res, h_bulk=res.h_bulk / math.sqrt(2),
            ligament_elements=max(3, res.ligament_elements + 1), h_cavity=h_cav))
    raise ValueError(f"unknown remeshed model {model!r}: choose from {', '.join(REMESHED)}")


def mirror_problem(cfg, design, models) -> str | None:
    """Why the ``*_sym`` of ``models`` cannot be meshed for this design's device, or None.

    Asked before any work (every rank sees the same config): a device without the mirror
    through its cavity (or the T-splitter) is one line, not a traceback from the mesher.
    """
    from pncdolfinx.geometry.devices import device_layout
    from pncdolfinx.meshing import MeshingError, mirror_line_x
    from pncdolfinx.optimize.evaluate import with_design

    with_it = with_design(cfg, design)
    for name in (m for m in models if m.endswith(SYM)):
        c = mirrored(with_it) if name in GLUED else refined(with_it, name)
        try:
            mirror_line_x(device_layout(c), c.resolution)
        except MeshingError as e:
            return f"--models {name}: {e}"
    return None


def _cavity_mode(modes, W: float, like: dict | None = None):
    """The cavity mode (at least 10% of its energy in the cavity) a model is reported on.

    Without ``like``: the one nearest the target. With ``like`` (the optimizer's model's
    mode, ``{"W0", "Q"}``): the one nearest it in log Q, among those within the sweep's
    reach of the target (W (1 -+ MAX_SPAN)), so that a refined model follows the same
    resonance even where a second cavity mode (Fig. 3c: a sharp R_A beside a broad R_B) is
    nearer the target on that mesh. (The in-plane cavities move by up to 1.2% from the
    optimizer's model to the finer P2 mesh, Fig. 10: a window of 0.5% had lost a pair's
    followed mode there and reported its partner, Q 1.6e7 against 3.5e5.) Where the
    followed mode's parity under the mirror through the cavity is clear (even or odd,
    :func:`~pncdolfinx.analysis.symmetry.parity_label`), only the modes of the same clear
    parity are candidates, if there are any: the two members of a near-degenerate pair are
    one of each, and Q cannot tell them apart where their Q are not converged.
    """
    if like is not None:
        near = _candidates(modes, W, like)
        if near:
            return min(near, key=lambda m: (_q_distance(m, like), abs(m.W.real - like["W0"])))
    cav = [m for m in modes if m.fraction >= 0.1]
    if not cav:
        return None
    return min(cav, key=lambda m: abs(m.W.real - W))


def _followable(modes, W: float) -> list:
    """The cavity modes (10% of their energy in the cavity) within W (1 -+ MAX_SPAN)."""
    return [m for m in modes if m.fraction >= 0.1 and abs(m.W.real - W) <= MAX_SPAN * W]


def _candidates(modes, W: float, like: dict) -> list:
    """The modes a refined model may follow: :func:`_followable`, of like's clear parity.

    All of :func:`_followable` when like's parity is mixed or unknown, or when no mode of
    this model has that parity clearly (its mesh mixes the pair): then Q alone decides.
    """
    near = _followable(modes, W)
    label = parity_label(like.get("parity"))
    if label not in ("even", "odd"):
        return near
    same = [m for m in near if parity_label(getattr(m, "parity", None)) == label]
    return same or near


def _q_distance(m, like: dict) -> float:
    """|log(Q / like's Q)|: how far a mode is in Q from the one followed."""
    return abs(math.log(m.Q / like["Q"]))


def _rivals(modes, W: float, like: dict, chosen) -> list:
    """Cavity modes :func:`_cavity_mode` could have followed nearly as well as ``chosen``.

    Those of :func:`_candidates` whose :func:`_q_distance` exceeds the chosen one's by
    less than log 2: a pair whose Q is not converged on this model, where following by Q
    is a guess that the report must say (a mode of the other clear parity is no rival).
    """
    gap = _q_distance(chosen, like) + math.log(2)
    return [m for m in _candidates(modes, W, like)
            if m is not chosen and _q_distance(m, like) <= gap]


def _mixed(m) -> bool:
    return parity_label(getattr(m, "parity", None)) == "mixed"


def _line(data: dict, W0: float):
    """Index of the dip of a spectrum (``spectrum.json`` layout) nearest W0 (None without)."""
    res = data["resonances"]
    dips = [i for i, r in enumerate(res) if r["kind"] == "dip"]
    if not dips:
        return None
    return min(dips, key=lambda i: abs(res[i]["W0"] - W0))


def _mode_dict(m) -> dict:
    out = {"W0": float(m.W.real), "Q": float(m.Q), "fraction": float(m.fraction)}
    if getattr(m, "parity", None) is not None:
        out["parity"] = float(m.parity)
    return out


def _mode_text(m) -> str:
    """``0.5266519 (Q 3.532e+05, odd -0.98)``: a mode for the progress messages."""
    p = getattr(m, "parity", None)
    return f"{m.W.real:.7f} (Q {m.Q:.4g}" + (
        f", {parity_label(p)} {p:+.2f})" if p is not None else ")")


def _summary(data: dict, mode: dict | None, W: float, dofs: int, seconds: float,
             modes: list[dict] = ()) -> dict:
    """One model's summary from its spectrum (``spectrum.json`` layout) and cavity modes.

    ``mode`` is the cavity mode the model is reported on and ``modes`` every cavity mode
    found near the target (dicts ``W0, Q, fraction``).
    """
    Ws, Ts = np.asarray(data["W"], dtype=float), np.asarray(data["T"], dtype=float)
    out = {"dofs": int(dofs), "seconds": seconds, "solves": len(Ws),
           "cavity_modes": sorted((m for m in modes if m["fraction"] >= 0.1),
                                  key=lambda m: m["W0"])}
    if mode is not None:
        out["mode"] = dict(mode)
    i = _line(data, mode["W0"] if mode is not None else W)
    k = int(np.argmin(Ts))  # a solved sample, for checks that re-solve one frequency
    out["check"] = {"W": float(Ws[k]), "T": float(Ts[k])}
    at = np.argmin(np.abs(Ws - W))
    out["T_target"] = float(Ts[at]) if abs(Ws[at] - W) < 1e-12 * W else None
    if i is not None:
        r, est = data["resonances"][i], data["q_estimates"][i]
        out["dip"] = {"W0": r["W0"], "T0": r["T0"], "efficiency": r["efficiency"],
                      "Q_fwhm": r["Q"], "samples_in_fwhm": r["samples_in_fwhm"]}
        for key in ("eigen", "rational", "fano"):
            if "Q" in est.get(key, {}):
                out["dip"][f"Q_{key}"] = float(est[key]["Q"])
        if "q" in est.get("fano", {}):
            out["dip"]["fano_q"] = float(est["fano"]["q"])
        agree = est.get("agreement", {})
        # the estimates disagree (a neighbouring resonance distorts the line): the FWHM is
        # then not the Q, and the trusted estimate (the eigenfrequency's) is
        out["dip"]["flagged"] = bool(agree.get("flag", False))
        out["dip"]["Q_trusted"] = agree.get("Q")
        out["dip"]["trust"] = agree.get("trust")
        out["dip"]["offset_linewidths"] = (r["W0"] - W) / _linewidth(out["dip"])
    return out


def _linewidth(dip: dict) -> float:
    """The line's width in W: from its trusted Q (the FWHM's when none is trusted)."""
    return dip["W0"] / (dip.get("Q_trusted") or dip["Q_fwhm"])


def refresh(outdir, W: float, progress=None) -> dict:
    """Rebuild every model's summary in ``outdir/converge.json`` from its saved spectrum.

    No solving: for when the summary's or a spectral Q estimate's definition changed after
    the runs (each ``spectrum.json`` gets its estimates derived again,
    :func:`pncdolfinx.spectrum.reestimate`). The dofs, timings and cavity modes of each
    model are kept. A spectrum saved without its samples keeps its saved estimates (they
    cannot be derived again); ``progress(message)`` names each such model.
    """
    from pncdolfinx.spectrum import reestimate

    out = Path(outdir)
    path = out / "converge.json"
    done = json.loads(path.read_text())
    for name, s in done.items():
        spec = out / name / "spectrum.json"
        if not spec.exists():
            continue
        saved = json.loads(spec.read_text())
        data = reestimate(saved)
        if data is saved:
            if progress:
                progress(f"{name}: {spec} has no saved samples: its Q estimates are kept "
                         "as they were judged, not derived again")
        else:
            write_json(spec, data)
        modes = s.get("cavity_modes") or [  # summaries older than cavity_modes: the sweep's
            {k: m[k] for k in ("W0", "Q", "fraction")} for m in data.get("modes", [])
            if all(k in m for k in ("W0", "Q", "fraction"))] or (
            [s["mode"]] if s.get("mode") else [])
        done[name] = _summary(data, s.get("mode"), W, s["dofs"], s["seconds"], modes)
    _shifts(done)
    write_json(path, done)
    return done


def _shifts(done: dict) -> None:
    """Each model's shift of W0 from the optimizer's model's, in its linewidths."""
    base = done.get("optimizer", {}).get("dip")
    for s in done.values():
        if base and "dip" in s:
            s["shift_linewidths"] = (s["dip"]["W0"] - base["W0"]) / _linewidth(base)


def converge(cfg, opt, design, *, comm, outdir, models=DEFAULT_MODELS, cache=None,
             progress=None, n_points: int = 11, max_solves: int = 40,
             low_memory: bool = False, follow: dict | None = None) -> dict:
    """The optimized design's resonance on each model; ``converge.json`` in ``outdir``.

    Args:
        cfg: the device configuration the optimization ran on.
        opt: its :class:`~pncdolfinx.optimize.run.Optimization`.
        design: the optimized 0/1 design.
        comm: world communicator (the optimizer's model is solved on rank 0, the remeshed
            ones on all ranks).
        outdir: folder; each model sweeps in ``outdir/<model>/`` (resumable).
        models: which of :data:`MODELS`.
        cache: mesh cache folder.
        progress: callback ``progress(message)`` (rank 0).
        n_points: points of each sweep's initial uniform pass.
        max_solves: the solve budget of each sweep.
        low_memory: solve the remeshed models with one matrix in memory at a time
            (:class:`~pncdolfinx.spectrum.DeviceModel`'s ``low_memory``; the optimizer's
            model is not affected).
        follow: ``{"W0", "Q"}``: the resonance the refined models follow when
            ``converge.json`` holds no optimizer's model (a committed design solved
            elsewhere on it: its documented mode), so that of a near-degenerate pair they
            report the same mode; without either, the cavity mode nearest the target.

    Returns:
        ``{model: summary}`` (rank 0; the other ranks get the same), each with the mode,
        the dip (W0, efficiency, Q estimates, offset from the target in linewidths), T at the
        target, dofs, solves and seconds.
    """
    from pncdolfinx.optimize.evaluate import with_design
    from pncdolfinx.parallel import idle_barrier
    from pncdolfinx.solvers import lu  # noqa: F401  (PETSc initializes on every rank, here:
    from pncdolfinx.spectrum import DeviceModel  # not first inside a rank-0-only branch)

    def say(msg: str) -> None:
        if progress is not None and comm.rank == 0:
            progress(msg)

    out = Path(outdir)
    path = out / "converge.json"
    done = _read_done(out, comm)
    for name in models:
        if name in done and (name != "optimizer" or (out / "field.npz").exists()):
            say(f"{name}: done before (converge.json)")
            continue
        folder = out / name
        if comm.rank == 0:
            folder.mkdir(parents=True, exist_ok=True)
        comm.barrier()
        t0 = time.perf_counter()
        summary = None
        if name in GLUED:
            if comm.rank == 0:
                sym = name == "optimizer_sym"
                base = mirrored(cfg) if sym else cfg  # (its sweep's records keyed by it)
                model = optimizer_model(base, opt, design, cache=cache)
                like = (done.get("optimizer", {}).get("mode") or follow) if sym else None
                summary = done.get(name) or _sweep(model, with_design(base, design), opt,
                                                   folder, say, n_points, max_solves, t0,
                                                   like=like)
                if not sym:  # (again, if deleted)
                    _field(model, model.ev.ext.dm.layout, summary, opt, out)
                model.free()  # (the exterior's K and M: freed when the model was glued)
                del model
            idle_barrier(comm)
            summary = comm.bcast(summary, root=0)
        else:
            c = refined(with_design(cfg, design), name)
            model = DeviceModel(c, opt.polarization, comm=comm, cache=cache,
                                low_memory=low_memory)
            like = done.get("optimizer", {}).get("mode") or follow
            if like is None:
                say(f"{name}: no optimizer's model in converge.json and no mode to follow "
                    "(converge.py --follow W0,Q): it follows the cavity mode nearest the "
                    "target, of a near-degenerate pair perhaps not the optimizer's")
            summary = _sweep(model, c, opt, folder, say, n_points, max_solves, t0, like=like)
            model.free()  # (collective) not beside the next model's: P3 and h do not fit
            del model     # side by side in 24 GB on the in-plane devices
        gc.collect()  # on every rank at the same point (PETSc objects left in cycles)
        done[name] = summary
        _shifts(done)
        if comm.rank == 0:
            write_json(path, done)
        d = summary.get("dip")
        say(f"{name} ({summary['dofs']} dofs, {summary['solves']} solves, "
            f"{summary['seconds']:.0f} s): "
            + (f"dip W0 = {d['W0']:.7f}, drop {100 * d['efficiency']:.2f}%, "
               f"Q (FWHM) {d['Q_fwhm']:.4g}" if d else "no dip found"))
    return done


def optimizer_model(cfg, opt, design, *, cache=None):
    """The design on the optimizer's own model: the target's exterior glued to its cavity.

    One rank (``MPI.COMM_SELF``), as the GA scored it; no sidebands and no condensation
    (the glued device needs neither). The model :func:`converge` reports as ``optimizer``.
    """
    from mpi4py import MPI

    from pncdolfinx.optimize.run import make_evaluator

    ev = make_evaluator(cfg, replace(opt, q_min=0.0), MPI.COMM_SELF, design.shape[0],
                        cache=cache, condense=False)
    return ev.glued_device(design)


def _read_done(out: Path, comm) -> dict:
    """``out/converge.json`` as rank 0 reads it, on every rank (``{}`` before the first model)."""
    done = {}
    if comm.rank == 0 and (out / "converge.json").exists():
        done = json.loads((out / "converge.json").read_text())
    return comm.bcast(done, root=0)


def _flanks(W0: float, Q: float) -> tuple[float, float, float]:
    """W0 - W0/(2Q), W0, W0 + W0/(2Q): a line's centre and its half-maximum points."""
    gamma = W0 / Q
    return W0 - gamma / 2, W0, W0 + gamma / 2


def probe_modes(cfg, opt, design, *, comm, outdir, model: str, modes=None, cache=None,
                low_memory: bool = False, progress=None) -> list[dict]:
    """T at the cavity modes a model's sweep did not follow: is each bright or dark?

    A near-degenerate pair's second mode can lie outside the sweep's window (six
    linewidths about the mode it follows). For each mode, T is solved at its W0 and at
    W0 -+ W0 / (2 Q), half its linewidth each side, all in one batch
    (:meth:`~pncdolfinx.spectrum.DeviceModel.evaluate_many`) on the remeshed ``model``: a
    bright mode dips at its W0 and recovers toward the sides, a dark one leaves T near 1.

    Args:
        cfg: the device configuration the optimization ran on.
        opt: its :class:`~pncdolfinx.optimize.run.Optimization`.
        design: the optimized 0/1 design.
        comm: world communicator.
        outdir: :func:`converge`'s folder; ``converge.json`` must hold ``model``.
        model: a remeshed model (:data:`REMESHED`).
        modes: ``[{"W0", "Q"}, ...]`` to probe; default: the model's ``cavity_modes``
            other than the one its sweep followed.
        cache: mesh cache folder.
        low_memory: one matrix in memory at a time (as :func:`converge`).
        progress: callback ``progress(message)`` (rank 0), one line a frequency.

    Returns:
        ``[{"W0", "Q", "T": [T(W0 - g/2), T(W0), T(W0 + g/2)], "W": [...]}, ...]`` (every
        rank), also written to ``outdir/<model>/probes.json``.
    """
    from pncdolfinx.optimize.evaluate import with_design
    from pncdolfinx.spectrum import DeviceModel

    if model not in REMESHED:
        raise ValueError(f"probe_modes: model {model!r}: choose a remeshed model "
                         f"({', '.join(REMESHED)})")
    out = Path(outdir)
    done = _read_done(out, comm)
    if model not in done:
        raise ValueError(f"probe_modes: {out / 'converge.json'} has no {model!r} model: "
                         f"run converge.py --models {model} first")
    if modes is None:
        followed = (done[model].get("mode") or {}).get("W0")
        modes = [m for m in done[model].get("cavity_modes", []) if m["W0"] != followed]
    Ws = [W for m in modes for W in _flanks(m["W0"], m["Q"])]  # (as the sweep's)
    if not Ws:  # (no other mode: nothing to solve, and no stale probes.json left)
        if comm.rank == 0:
            write_json(out / model / "probes.json", [])
        return []
    dm = DeviceModel(refined(with_design(cfg, design), model), opt.polarization, comm=comm,
                     cache=cache, low_memory=low_memory)
    t0 = time.perf_counter()
    T = []
    for p in dm.evaluate_many(Ws):
        T.append(p["phi_out"] / p["phi_out_ref"])
        if progress is not None and comm.rank == 0:
            progress(f"  {model}: W = {p['W']:.9f}  T = {T[-1]:.5f}  "
                     f"({time.perf_counter() - t0:.0f} s)")
    dm.free()
    probes = [{"W0": m["W0"], "Q": m["Q"], "W": Ws[3 * i:3 * i + 3], "T": T[3 * i:3 * i + 3]}
              for i, m in enumerate(modes)]
    if comm.rank == 0:
        write_json(out / model / "probes.json", probes)
    return probes


def _field(glued, layout, summary: dict, opt, out: Path) -> None:
    """``field.*`` of the optimizer's model at its dip (at the target without one)."""
    from mpi4py import MPI

    from pncdolfinx.resonance import save_field

    W = summary["dip"]["W0"] if "dip" in summary else opt.W
    glued.evaluate(W)
    save_field(glued.last_field, layout, out, "field", comm=MPI.COMM_SELF,
               title=f"{opt.polarization} |u| at W = {W:.7f} (optimizer's model)")


def _max_q(modes, lo: float, hi: float) -> float:
    """The sweep's ``max_q``: the default, raised to 10 x the sharpest cavity mode in [lo, hi].

    A design whose mode is sharper than the default 1e6 (the paper's Fig. 11 reports
    1.6e6) would otherwise have its line reported unresolved instead of measured.
    """
    from pncdolfinx.params import Sweep

    q = [m.Q for m in modes if lo <= m.W.real <= hi and np.isfinite(m.Q)]
    return max([Sweep.max_q, *(10.0 * x for x in q)])


#: The sweep window's bound, relative to the target: a low-Q mode's six linewidths would
#: otherwise run past the guided band of the reference guide (Fig. 7 at H = 0, Q 51:
#: 0.540-0.698, and T = 850 at 0.538, where the reference guide carries almost nothing).
MAX_SPAN = 0.04


def sweep_window(W: float, W0: float, gamma: float) -> tuple[float, float]:
    """Six linewidths ``gamma`` around the target ``W`` and the mode ``W0``, within W (1 -+ 4%)."""
    lo, hi = min(W, W0) - 6 * gamma, max(W, W0) + 6 * gamma
    return max(lo, W * (1 - MAX_SPAN)), min(hi, W * (1 + MAX_SPAN))


def _sweep(model, cfg, opt, folder, say, n_points, max_solves, t0, like=None) -> dict:
    """Mode, then a sweep around it and the target: the summary of one model."""
    from pncdolfinx.params import Sweep
    from pncdolfinx.spectrum import ModeRecord, compute_spectrum, model_key
    from pncdolfinx.viz import plot_spectrum

    W = opt.W
    # (kept in the sweep's record: a resumed P3 sweep does not redo its 10 min mode solve)
    modes = ModeRecord(model, folder / "modes.jsonl", model_key(cfg, opt.polarization),
                       progress=say).modes(W, nev=4)
    mode = _cavity_mode(modes, W, like)
    if like is not None and mode is not None:
        for m in _rivals(modes, W, like, mode):
            say(f"{folder.name}: cavity mode {_mode_text(m)} is nearly as near the followed "
                f"Q {like['Q']:.4g} as {_mode_text(mode)}, the one reported: a pair whose Q "
                "is not converged here (both in cavity_modes; --probe solves T at the other)"
                + (": their parities are mixed, the mesh couples the pair"
                   if _mixed(m) or _mixed(mode) else ""))
    if mode is not None:
        W0, gamma = mode.W.real, mode.W.real / mode.Q
        lo, hi = sweep_window(W, W0, gamma)
        below, _, above = _flanks(W0, mode.Q)
        extra = [W, W0, below, above]
    else:
        lo, hi, extra = W * (1 - 3e-4), W * (1 + 3e-4), [W]
    say(f"sweeping {lo:.7f} .. {hi:.7f} ({model.dofs} dofs)"
        + (f": cavity mode {_mode_text(mode)}" if mode else ": no mode")
        + (f" (window clamped to W (1 -+ {100 * MAX_SPAN:g}%))"
           if mode and hi - lo < 12 * gamma else ""))
    sweep = Sweep(polarization=opt.polarization, W_min=lo, W_max=hi, n_points=n_points,
                  max_solves=max_solves, max_q=_max_q(modes, lo, hi))
    spec = compute_spectrum(cfg, sweep, comm=model.comm, model=model, outdir=folder,
                            progress=say, extra_W=extra)
    if model.comm.rank == 0:
        spec.save(folder / "spectrum.json")
        plot_spectrum(spec.to_dict(), folder / "spectrum.png",
                      title=f"{folder.name}: {model.dofs} dofs")
    return _summary(spec.to_dict(), _mode_dict(mode) if mode is not None else None, W,
                    model.dofs, time.perf_counter() - t0, [_mode_dict(m) for m in modes])
