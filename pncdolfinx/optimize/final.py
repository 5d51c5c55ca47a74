"""Spectra, resonances, Q and fields of an optimized cavity: what ``pnc optimize`` ends with.

With the pixel or condensed evaluator the design is swept on the optimizer's own mesh (the exterior
glued to the cavity mesh, :class:`~pncdolfinx.optimize.condensed.GluedDevice`, serial on
rank 0): ``spectrum.json/png``, ``field.*``. A resonance of Q ~ 1e5 moves by more than its
width when the device is remeshed, so the remeshed full model's spectrum, which every
evaluator also gets (all ranks), is the mesh-sensitivity check (``remeshed/``) rather than
the result.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["final_spectra", "target_ladder"]


def target_ladder(W: float) -> np.ndarray:
    """Frequencies around the target, at relative offsets 1e-6 ... 3e-4 on both sides.

    The optimized resonance sits near the target and may be 1e-5 W wide, far narrower than
    the uniform step of the sweep.
    """
    ladder = W * (1 + np.outer([-1, 1], [1e-6, 3e-6, 1e-5, 3e-5, 1e-4, 3e-4]).ravel())
    return np.append(ladder, W)


def _report(spec, where: str, W: float) -> list[str]:
    lines = []
    for r, est in zip(spec.resonances, spec.q_estimates, strict=True):
        q_fit = {k: est[k]["Q"] for k in ("fano", "rational", "eigen") if "Q" in est.get(k, {})}
        lines.append(f"[{where}] {r.kind} at W0 = {r.W0:.7f} (target {W}): efficiency "
                     f"{100 * r.efficiency:.1f}%, Q (FWHM) {r.Q:.4g}, "
                     + ", ".join(f"Q ({k}) {q:.4g}" for k, q in q_fit.items())
                     + ("; no pole of its own (the maximum between two resonances)"
                        if est.get("own_pole") is False else ""))
    for m in getattr(spec, "modes", []):
        lines.append(f"[{where}] cavity mode W0 = {m['W0']:.7f}, Q = {m['Q']:.4g}: "
                     f"{m['samples_in_fwhm']} samples in its FWHM"
                     + ("" if m["resolved"] else " (unresolved)"))
    return lines


def final_spectra(cfg, opt, design, *, comm, outdir, cache=None, progress=None) -> dict:
    """Sweep the optimized design around its target and picture its field there.

    Args:
        cfg: the device configuration the optimization ran on.
        opt: its :class:`~pncdolfinx.optimize.run.Optimization`.
        design: the optimized (filtered) 0/1 design.
        comm: world communicator (every rank calls).
        outdir: the optimization's output folder.
        cache: mesh cache folder.
        progress: callback ``progress(message)`` (called on rank 0 only).

    Returns:
        ``{"optimizer": Spectrum | None, "remeshed": Spectrum}``; the first only with the
        pixel or condensed evaluator and only on rank 0.
    """
    from mpi4py import MPI

    from pncdolfinx.optimize.evaluate import with_design
    from pncdolfinx.parallel import idle_barrier
    from pncdolfinx.params import Sweep, omega_hat_from_W
    from pncdolfinx.resonance import save_field
    from pncdolfinx.spectrum import DeviceModel, compute_spectrum
    from pncdolfinx.viz import plot_spectrum

    def say(msg: str) -> None:
        if progress is not None and comm.rank == 0:
            progress(msg)

    out = Path(outdir)
    best_cfg = with_design(cfg, design)
    W = opt.W
    sweep = Sweep(polarization=opt.polarization, W_min=W * 0.997, W_max=W * 1.003,
                  n_points=13, max_solves=60)
    ladder = target_ladder(W)
    result: dict = {"optimizer": None}
    if opt.evaluator in ("pixel", "condensed"):
        from pncdolfinx.optimize.run import make_evaluator

        if comm.rank == 0:
            import dataclasses

            # the target's evaluator only (not the sidebands of a Q-aware objective)
            ev = make_evaluator(cfg, dataclasses.replace(opt, q_min=0.0), MPI.COMM_SELF,
                                design.shape[0], cache=cache)
            glued = ev.glued_device(design)
            say(f"spectrum on the optimizer's mesh ({glued.dofs} dofs, serial)")
            spec = compute_spectrum(best_cfg, sweep, comm=MPI.COMM_SELF, model=glued,
                                    outdir=out, progress=say, extra_W=ladder)
            spec.save(out / "spectrum.json")
            plot_spectrum(spec.to_dict(), out / "spectrum.png",
                          title="optimized cavity (optimizer's mesh)")
            glued.evaluate(W)
            save_field(glued.last_field, ev.ext.dm.layout, out, "field", comm=MPI.COMM_SELF,
                       title=f"{opt.polarization} |u| at the target W = {W}")
            for line in _report(spec, "optimizer's mesh", W):
                say(line)
            result["optimizer"] = spec
        idle_barrier(comm)  # the other ranks wait without spinning a core
        out = out / "remeshed"
        if comm.rank == 0:
            out.mkdir(exist_ok=True)
        comm.barrier()
    model = DeviceModel(best_cfg, opt.polarization, comm=comm, cache=cache)
    say(f"spectrum of the remeshed device ({model.dofs} dofs)")
    spec = compute_spectrum(best_cfg, sweep, comm=comm, model=model, outdir=out,
                            progress=say, extra_W=ladder)
    if comm.rank == 0:
        spec.save(out / "spectrum.json")
        plot_spectrum(spec.to_dict(), out / "spectrum.png", title="optimized cavity, remeshed")
    u = model.device.solve(float(omega_hat_from_W(W)))
    save_field(u, model.mesh.layout, out, "field", comm=comm,
               title=f"{opt.polarization} |u| at the target W = {W}")
    for line in _report(spec, "device" if opt.evaluator == "full" else "remeshed", W):
        say(line)
    result["remeshed"] = spec
    return result
