"""The ``pnc`` command line.

::

    pnc mesh CONFIG [-o OUTDIR]      # mesh a device: .msh, XDMF, PNG picture, JSON summary
    pnc bands CONFIG [-o OUTDIR]     # Bloch bands, gaps, waveguide dispersion: JSON + PNG
    pnc spectrum CONFIG [--check-pml] # transmission spectrum, resonances; PML reflection
    pnc mode CONFIG                  # complex-frequency cavity modes, Q, mode pictures
    pnc optimize CONFIG [--resume]   # GA topology optimization (mpiexec -n P: in parallel)
    pnc plot RESULT_DIR              # regenerate all pictures from saved results

Every command reads a TOML config (see :mod:`pncdolfinx.config`) and writes its results
under an output folder (default ``results/<config name>/``). Only rank 0 prints and writes
the small files; errors in the input are reported as one line, not a traceback.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

from pncdolfinx.geometry.devices import device_layout
from pncdolfinx.params import ParameterError

__all__ = ["main"]


def _comm():
    from mpi4py import MPI

    from pncdolfinx import _stack  # noqa: F401
    from pncdolfinx.parallel import limit_blas_threads

    limit_blas_threads(MPI.COMM_WORLD)
    return MPI.COMM_WORLD


def _say(comm, *args) -> None:
    if comm.rank == 0:
        print(*args, flush=True)


def _outdir(args, comm) -> Path:
    out = Path(args.output) if args.output else Path("results") / Path(args.config).stem
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    return out


def cmd_mesh(args) -> int:
    """Mesh a device, write the mesh, its picture and a JSON summary."""
    from pncdolfinx.config import load_config

    comm = _comm()
    cfg = load_config(args.config)
    layout = device_layout(cfg)
    out = _outdir(args, comm)
    from pncdolfinx.meshing import create_mesh

    n_holes = len(layout.holes()[0])
    _say(comm, f"meshing {layout.name}: {n_holes} holes, "
               f"box {layout.box.x1 - layout.box.x0:g} a x {layout.box.y1 - layout.box.y0:g} a")
    t0 = time.perf_counter()
    dm = create_mesh(layout, cfg.resolution, comm, cache=args.cache, verbose=args.verbose)
    summary = dm.summary()
    _say(comm, f"  {summary['cells']} cells, {summary['vertices']} vertices "
               f"({'from cache' if summary['cached'] else 'meshed'} in "
               f"{time.perf_counter() - t0:.1f} s), min quality {summary['min_quality_sicn']:.3f}")
    _write_xdmf(dm, out / "mesh.xdmf")
    if comm.rank == 0:
        shutil.copyfile(dm.path, out / "mesh.msh")
        (out / "mesh.json").write_text(json.dumps(summary, indent=1))
        from pncdolfinx.viz import plot_mesh

        plot_mesh(dm.path, layout, out / "mesh.png", title=f"{Path(args.config).name}: "
                  f"{layout.name}, {summary['cells']} cells")
    _say(comm, f"  wrote {out}/mesh.msh, mesh.xdmf, mesh.png, mesh.json")
    return 0


def cmd_bands(args) -> int:
    """Unit-cell bands, gaps and the waveguide dispersion of the configured lattice."""
    from pncdolfinx.bands import compute_bands
    from pncdolfinx.config import load_config, load_study

    comm = _comm()
    cfg = load_config(args.config)
    study = load_study(args.config, "bands")
    if args.no_supercell:
        import dataclasses

        study = dataclasses.replace(study, supercell=False)
    out = _outdir(args, comm)
    t0 = time.perf_counter()
    result = compute_bands(cfg, study, comm=comm, cache=args.cache,
                           progress=lambda msg: _say(comm, "  " + msg))
    if comm.rank == 0:
        result.save(out / "bands.json")
        from pncdolfinx.viz import plot_bands

        plot_bands(result.to_dict(), out / "bands.png",
                   title=f"{Path(args.config).name}: r/a = {cfg.lattice.r_over_a:g}")
        for pol, cell in result.unit_cell.items():
            for g in cell.gaps:
                print(f"{pol:8s} gap {g.lower:.4f} - {g.upper:.4f} W "
                      f"({100 * g.relative:.1f}%)")
            guide = result.waveguide.get(pol)
            if guide is not None:
                print(f"{pol:8s} guided modes per k_x: max {int(guide.guided_count().max())}")
    _say(comm, f"  wrote {out}/bands.json, bands.png in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_spectrum(args) -> int:
    """Transmission spectrum with adaptive refinement, or the PML check of the guide."""
    from pncdolfinx.config import load_config, load_study
    from pncdolfinx.spectrum import check_pml, compute_spectrum

    comm = _comm()
    cfg = load_config(args.config)
    sweep = load_study(args.config, "spectrum")
    out = _outdir(args, comm)
    t0 = time.perf_counter()
    say = lambda msg: _say(comm, "  " + msg)  # noqa: E731
    if args.check_pml:
        from pncdolfinx.params import Bands

        targets = sweep.check_W or (Bands().targets_sh if sweep.polarization == "sh"
                                    else Bands().targets_inplane)
        result = check_pml(cfg, sweep.polarization, targets, comm=comm, cache=args.cache,
                           progress=say)
        if comm.rank == 0:
            (out / "pml_check.json").write_text(json.dumps(result.to_dict(), indent=1))
        worst = max(result.reflection)
        _say(comm, f"  worst PML power reflection {worst:.2e} "
                   f"({'OK' if worst < 0.01 else 'ABOVE 1%'}); wrote {out}/pml_check.json")
        return 0
    from pncdolfinx.resonance import gap_warning
    from pncdolfinx.spectrum import check_resolution

    check_resolution(cfg, sweep.W_max, force=args.force)
    warn = gap_warning(cfg, sweep.polarization, sweep.W_min, sweep.W_max, comm=comm,
                       cache=args.cache)
    if warn:
        _say(comm, warn)
    _say(comm, f"spectrum of {cfg.device}, {sweep.polarization}, W in "
               f"[{sweep.W_min}, {sweep.W_max}], at most {sweep.max_solves} frequencies")
    from pncdolfinx.spectrum import DeviceModel

    model = DeviceModel(cfg, sweep.polarization, comm=comm, cache=args.cache, force=sweep.force,
                        low_memory=args.low_memory)
    spec = compute_spectrum(cfg, sweep, comm=comm, cache=args.cache, outdir=out, progress=say,
                            model=model)
    if comm.rank == 0:
        spec.save(out / "spectrum.json")
        from pncdolfinx.viz import plot_spectrum

        plot_spectrum(spec.to_dict(), out / "spectrum.png", title=Path(args.config).name)
    if not args.no_field:
        from pncdolfinx.params import omega_hat_from_W
        from pncdolfinx.resonance import save_field

        W = spec.headline_W()
        u = model.device.solve(float(omega_hat_from_W(W)))
        save_field(u, model.mesh.layout, out, "field", comm=comm,
                   title=f"{sweep.polarization} |u| at W = {W:.7f}")
        _say(comm, f"  field at W = {W:.7f}: {out}/field.png, field.npz, field.xdmf")
    for r, est in zip(spec.resonances, spec.q_estimates, strict=True):
        _say(comm, f"  {r.kind} at W0 = {r.W0:.7f}: Q = {r.Q:.4g} (FWHM {r.fwhm:.3g}, "
                   f"{r.samples_in_fwhm} samples), efficiency {100 * r.efficiency:.1f}%")
        for how in ("fano", "rational", "intensity", "eigen"):
            if "Q" in est.get(how, {}):
                _say(comm, f"      Q ({how:9s}) = {est[how]['Q']:.5g} at W0 = "
                           f"{est[how]['W0']:.7f}")
        agree = est.get("agreement", {})
        if agree.get("flag"):
            _say(comm, f"      the Q estimates disagree by {100 * agree['spread']:.0f}%: "
                       f"trusting {agree['trust']} ({agree['why']})")
    for p in spec.poles:
        if not p["resolved"]:
            _say(comm, f"  UNRESOLVED: a pole at W0 = {p['W0']:.7f} (Q = {p['Q']:.4g}) has "
                       f"{p['samples_in_fwhm']} samples in its FWHM")
    _say(comm, f"  {len(spec.W)} frequencies, {spec.dofs} dofs, {_solve_times(spec)}; "
               f"wrote {out}/spectrum.json, spectrum.png in {time.perf_counter() - t0:.1f} s")
    return 0


def _solve_times(spec) -> str:
    """The sweep's cost per frequency, of the frequencies this run solved itself."""
    solved = len(spec.W) - spec.resumed
    if not spec.resumed:
        return f"{spec.seconds_per_frequency:.1f} s each"
    if not solved:
        return f"all {spec.resumed} resumed from points.jsonl, none solved in this run"
    return (f"{spec.resumed} resumed from points.jsonl, {solved} solved in "
            f"{spec.seconds_per_frequency:.1f} s each")


def cmd_mode(args) -> int:
    """Complex-frequency cavity modes near a target frequency."""
    from pncdolfinx.config import load_config, load_study
    from pncdolfinx.resonance import find_modes, write_mode_result

    comm = _comm()
    cfg = load_config(args.config)
    search = load_study(args.config, "mode")
    out = _outdir(args, comm)
    t0 = time.perf_counter()
    _say(comm, f"modes of the {search.model} ({search.polarization}) near W = "
               f"{search.W_target}")
    result = find_modes(cfg, search, comm=comm, cache=args.cache)
    for m in result.modes:
        _say(comm, f"  W = {m.W.real:.7f} {m.W.imag:+.3e}i   Q = {m.Q:10.4g}   "
                   f"cavity energy {100 * m.fraction:5.1f}%")
    chars = ", ".join(f"{k} {v:+.4f}" for k, v in result.characters.items())
    _say(comm, f"  best mode symmetry (overlap with mirror images): {chars}")
    write_mode_result(result, out, comm=comm)
    _say(comm, f"  wrote {out}/mode.json, mode_field.png/.npz/.xdmf in "
               f"{time.perf_counter() - t0:.1f} s")
    return 0


def cmd_plot(args) -> int:
    """Regenerate every picture of a result folder from its saved files (no solving)."""
    import numpy as np

    from pncdolfinx import viz

    folder = Path(args.folder)
    if folder.exists() and not folder.is_dir():
        raise ParameterError(f"{folder} is a file: pnc plot takes the result folder that "
                             "holds it (e.g. the -o folder of pnc spectrum)")
    if not folder.is_dir():
        raise ParameterError(f"result folder {folder} does not exist")
    made = []

    def load_json(name):
        try:
            data = json.loads((folder / name).read_text())
        except (ValueError, UnicodeDecodeError) as e:
            raise ParameterError(f"{folder / name} is not valid JSON ({e})") from e
        if not isinstance(data, (dict, list)):
            raise ParameterError(f"{folder / name} does not hold a saved result")
        return data

    def guarded(name, draw):
        try:
            made.append(draw())
        except ParameterError:
            raise
        except (KeyError, ValueError, TypeError, IndexError, AttributeError) as e:
            raise ParameterError(f"{folder / name} is incomplete or not a pncdolfinx result "
                                 f"({type(e).__name__}: {e}); rerun the command that wrote "
                                 "it") from e

    def load_npz(name):
        try:
            return dict(np.load(folder / name, allow_pickle=False))
        except (OSError, ValueError, EOFError) as e:
            raise ParameterError(f"{folder / name} is not a readable .npz ({e})") from e
    if (folder / "mesh.json").exists() and (folder / "mesh.msh").exists():
        from pncdolfinx.geometry.layouts import layout_from_key

        summary = load_json("mesh.json")
        guarded("mesh.json", lambda: viz.plot_mesh(
            folder / "mesh.msh", layout_from_key(summary["layout_key"]), folder / "mesh.png"))
    if (folder / "bands.json").exists():
        data = load_json("bands.json")
        guarded("bands.json", lambda: viz.plot_bands(data, folder / "bands.png"))
    if (folder / "spectrum.json").exists():
        data = load_json("spectrum.json")
        guarded("spectrum.json", lambda: viz.plot_spectrum(data, folder / "spectrum.png"))
    if (folder / "history.json").exists():
        data = load_json("history.json")
        guarded("history.json", lambda: viz.plot_history(data, folder / "history.png"))
    if (folder / "adjoint_history.json").exists():
        data = load_json("adjoint_history.json")
        guarded("adjoint_history.json",
                lambda: viz.plot_adjoint_history(data, folder / "history.png"))
    if (folder / "best_design.npz").exists():
        d = load_npz("best_design.npz")
        guarded("best_design.npz", lambda: viz.plot_design(
            d["design"], folder / "best_design.png",
            title=f"best design, E/E_ref = {float(d['fitness']):.4g}"))
    for stem in ("field", "mode_field"):
        if (folder / f"{stem}.npz").exists():
            d = load_npz(f"{stem}.npz")
            guarded(f"{stem}.npz", lambda d=d, stem=stem: viz.plot_field(
                d, folder / f"{stem}.png", title=str(d["title"]),
                zoom=tuple(d["zoom"]) if d["zoom"].size else None,
                outlines=[tuple(r) for r in d["outlines"]]))
    if not made:
        raise ParameterError(f"{folder} holds no saved results (mesh.json, bands.json, "
                             "spectrum.json, history.json, best_design.npz, field.npz, "
                             "mode_field.npz)")
    for p in made:
        print(f"  wrote {p}")
    return 0


def cmd_optimize(args) -> int:
    """GA topology optimization of the cavity (MPI-parallel, resumable)."""
    import dataclasses

    import numpy as np

    from pncdolfinx.config import load_config, load_study
    from pncdolfinx.optimize.final import final_spectra
    from pncdolfinx.optimize.run import evaluator_factory, run_key, run_optimization

    comm = _comm()
    cfg = load_config(args.config)
    from pncdolfinx.optimize.condensed import design_cell

    design_cell(cfg)  # a device without a design cell is refused here, by name
    opt = load_study(args.config, "optimize")
    if args.generations is not None:
        opt = dataclasses.replace(opt, generations=args.generations)
    if args.refine_generations is not None:
        opt = dataclasses.replace(opt, refine_generations=args.refine_generations)
    if args.iterations is not None:
        opt = dataclasses.replace(opt, iterations=args.iterations)
    if args.evaluator is not None:
        opt = dataclasses.replace(opt, evaluator=args.evaluator)
    if args.seed is not None:  # another run of the same study: its own key, its own folder
        opt = dataclasses.replace(opt, seed=args.seed)
    from pncdolfinx.resonance import gap_warning
    from pncdolfinx.spectrum import check_resolution

    check_resolution(cfg, opt.W, force=args.force)
    out = _outdir(args, comm)
    warn = gap_warning(cfg, opt.polarization, opt.W, opt.W, comm=comm, cache=args.cache)
    if warn:
        _say(comm, warn)
    if opt.method == "adjoint":
        _say(comm, f"optimizing the {cfg.device} cavity by adjoint gradients and MMA "
                   f"({opt.polarization}, W = {opt.W}, {opt.N}x{opt.N} densities on the "
                   f"{opt.grid()}x{opt.grid()} pixel grid, {opt.iterations} iterations)")
    else:
        _say(comm, f"optimizing the {cfg.device} cavity with the {opt.evaluator} evaluator "
                   f"({opt.polarization}, W = {opt.W}, "
                   f"{opt.N}x{opt.N} for {opt.generations} generations"
                   + (f", then {2 * opt.N}x{2 * opt.N} for {opt.refine_generations}"
                      if opt.refine_generations else "") + f") on {comm.size} rank(s)"
                   + (f"; cavity meshed on the {opt.grid()}x{opt.grid()} pixel grid"
                      if opt.pixel_grid else "")
                   + (f"; Q-aware: T >= 1/2 asked at W (1 -+ 1/(2 x {opt.q_min:g}))"
                      if opt.q_min else ""))
    say = lambda msg: _say(comm, "  " + msg)  # noqa: E731
    if opt.method == "adjoint":
        from pncdolfinx.optimize.adjoint import run_adjoint

        result = run_adjoint(cfg, opt, comm=comm, outdir=out, cache=args.cache,
                             resume=args.resume, progress=say, config_key=run_key(cfg, opt))
    else:
        result = run_optimization(cfg, opt, comm=comm, outdir=out,
                                  evaluator_factory=evaluator_factory(args.cache, world=comm,
                                                                      progress=say),
                                  resume=args.resume, config_key=run_key(cfg, opt),
                                  progress=say)
    if comm.rank == 0:
        from pncdolfinx import viz

        np.savez_compressed(out / "best_design.npz", design=result.best_design,
                            fitness=result.best_fitness)
        viz.plot_design(result.best_design, out / "best_design.png",
                        title=f"best design, {'fitness' if opt.q_min else 'E/E_ref'} = "
                              f"{result.best_fitness:.4g}")
        if opt.method == "adjoint":
            viz.plot_adjoint_history(result.history, out / "history.png")
        else:
            viz.plot_history(json.loads((out / "history.json").read_text()),
                             out / "history.png")
        (out / "result.json").write_text(json.dumps(result.to_dict(), indent=1))
    _say(comm, f"  wrote {out}/best_design.npz/.png, history.png, result.json")
    if not args.no_spectrum:
        final_spectra(cfg, opt, result.best_design, comm=comm, outdir=out, cache=args.cache,
                      progress=say)
    return 0


def _write_xdmf(dm, path: Path) -> None:
    import dolfinx.io

    mesh = dm.mesh
    mesh.topology.create_connectivity(mesh.topology.dim - 1, mesh.topology.dim)
    with dolfinx.io.XDMFFile(mesh.comm, str(path), "w") as f:
        f.write_mesh(mesh)
        f.write_meshtags(dm.cell_tags, mesh.geometry)
        f.write_meshtags(dm.facet_tags, mesh.geometry)


def _out_of_core_option(parser) -> None:
    """``--out-of-core FOLDER`` (set up in :func:`main`, before the command runs)."""
    parser.add_argument("--out-of-core", metavar="FOLDER",
                        help="write the MUMPS factors to files in FOLDER instead of memory "
                             "(default $PNC_OUT_OF_CORE; slower, for models too large in "
                             "core)")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pnc", description="Phononic-crystal filter design "
                                "with FEniCSx (see README.md).")
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("mesh", help="mesh a device and picture it")
    m.add_argument("config", help="TOML config file")
    m.add_argument("-o", "--output", help="output folder (default results/<config name>)")
    m.add_argument("--cache", help="mesh cache folder (default $PNC_MESH_CACHE or ./meshes)")
    m.add_argument("--verbose", action="store_true", help="show gmsh's own output")
    m.set_defaults(func=cmd_mesh)
    b = sub.add_parser("bands", help="band structure, gaps and waveguide dispersion")
    b.add_argument("config", help="TOML config file (tables [lattice], [material], [bands], ...)")
    b.add_argument("-o", "--output", help="output folder (default results/<config name>)")
    b.add_argument("--cache", help="mesh cache folder")
    b.add_argument("--no-supercell", action="store_true", help="skip the waveguide dispersion")
    b.set_defaults(func=cmd_bands)
    s = sub.add_parser("spectrum", help="transmission spectrum, resonances, Q, efficiency")
    s.add_argument("config", help="TOML config file (device tables and [spectrum])")
    s.add_argument("-o", "--output", help="output folder (default results/<config name>)")
    s.add_argument("--cache", help="mesh cache folder")
    _out_of_core_option(s)
    s.add_argument("--low-memory", action="store_true",
                   help="one matrix in memory at a time: device and reference solved one "
                        "after the other, each factorization freed after its solve "
                        "(slower; for models whose matrices do not fit side by side)")
    s.add_argument("--check-pml", action="store_true",
                   help="measure the PML reflection of the straight guide instead")
    s.add_argument("--no-field", action="store_true", help="skip the field picture")
    s.add_argument("--force", action="store_true",
                   help="run even below 6 elements per shear wavelength")
    s.set_defaults(func=cmd_spectrum)
    md = sub.add_parser("mode", help="complex-frequency cavity modes, Q and mode pictures")
    md.add_argument("config", help="TOML config file (device tables and [mode])")
    md.add_argument("-o", "--output", help="output folder (default results/<config name>)")
    md.add_argument("--cache", help="mesh cache folder")
    _out_of_core_option(md)
    md.set_defaults(func=cmd_mode)
    op = sub.add_parser("optimize", help="GA topology optimization of the cavity")
    op.add_argument("config", help="TOML config file (device tables and [optimize])")
    op.add_argument("-o", "--output", help="output folder (default results/<config name>)")
    op.add_argument("--cache", help="mesh cache folder")
    _out_of_core_option(op)
    op.add_argument("--resume", action="store_true", help="continue from the checkpoint")
    op.add_argument("--generations", type=int, help="override [optimize] generations")
    op.add_argument("--refine-generations", type=int,
                    help="override [optimize] refine_generations (0: no 2N x 2N stage)")
    op.add_argument("--iterations", type=int, help="override [optimize] iterations (adjoint)")
    op.add_argument("--evaluator", choices=("pixel", "condensed", "full"),
                    help="override [optimize] evaluator (default pixel)")
    op.add_argument("--seed", type=int,
                    help="override [optimize] seed (the GA's random stream; stage 2 uses "
                         "seed + 1): another run of the same study")
    op.add_argument("--force", action="store_true",
                    help="run even below 6 elements per shear wavelength")
    op.add_argument("--no-spectrum", action="store_true",
                    help="skip the spectrum and field of the final design")
    op.set_defaults(func=cmd_optimize)
    pl = sub.add_parser("plot", help="regenerate the pictures of a result folder")
    pl.add_argument("folder", help="a folder written by pnc mesh/bands/spectrum/mode")
    pl.set_defaults(func=cmd_plot)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pnc`` console script."""
    args = _parser().parse_args(argv)
    from pncdolfinx.meshing import MeshingError
    from pncdolfinx.optimize.checkpoint import CheckpointError
    from pncdolfinx.solvers.modes import ModeNotFoundError

    try:
        if getattr(args, "out_of_core", None):
            from pncdolfinx.solvers.lu import set_out_of_core

            set_out_of_core(args.out_of_core)
        return args.func(args)
    except (ParameterError, MeshingError, ModeNotFoundError, CheckpointError) as e:
        _fail(args.command, f"error: {e}", 2)
        return 2
    except (OSError, UnicodeDecodeError) as e:  # a file that cannot be read or written
        where = f" ({e.filename})" if getattr(e, "filename", None) else ""
        _fail(args.command, f"error: {e.strerror or e}{where}"
              if isinstance(e, OSError) else f"error: {e}", 2)
        return 2
    except Exception:
        import traceback

        world = _world()
        if world is None or world.size == 1:
            raise
        traceback.print_exc()
        _fail(args.command, "error: an unexpected failure (traceback above)", 1)
        return 1


def _world():
    """MPI's world communicator when MPI is running, else None."""
    if "mpi4py.MPI" not in sys.modules:
        return None
    from mpi4py import MPI

    return MPI.COMM_WORLD if MPI.Is_initialized() and not MPI.Is_finalized() else None


def _fail(command: str, message: str, code: int) -> None:
    """Print the one-line error once and end every rank of an MPI run.

    An error raised on one rank only (a bad output path seen by rank 0, a corrupt log)
    would leave the others waiting in a collective for ever: the run is aborted instead.
    Rank 0 prints; another rank prints only when it is still alive after a moment (so the
    error was its alone). The printing rank waits half a second before the abort, so that
    mpiexec passes its line on.
    """
    world = _world()
    if world is None or world.size == 1:
        print(f"pnc {command}: {message}", file=sys.stderr, flush=True)
        return
    if world.rank != 0:
        time.sleep(1.0)
    print(f"pnc {command}: {message}" + (f" [rank {world.rank}]" if world.rank else ""),
          file=sys.stderr, flush=True)
    # mpiexec forwards a rank's stderr through its proxy; an abort at once can kill the
    # proxy before it has passed the line on (seen under load: exit 2, empty stderr)
    time.sleep(0.5)
    world.Abort(code)


if __name__ == "__main__":
    sys.exit(main())
