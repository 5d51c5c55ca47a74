"""Memory and time of one device factorization in core and out of core (MUMPS ICNTL(22)).

Builds a paper config's device (its committed design, remeshed P2 or P3), and factors and
solves A(omega) at the target twice: in core, then out of core with the factors in a
folder. Prints, per rank, the memory each way (MUMPS's INFO(16): the megabytes it
allocated for the factorization; and the peak resident memory of the step, from
/proc/self/status after resetting it), the factor files' size, and the times, with their
ratios measured in this run; and checks that the two fields agree. Linux only.

    mpiexec -n 2 .venv/bin/python benchmarks/out_of_core.py [CONFIG] [--design F] [--model M]

Default: the Fig. 9b in-plane filter on P2 (about 1 M dofs, 2-3 min on 2 ranks). The
folder defaults to ``$PNC_OUT_OF_CORE`` or a temporary one on the results disk
(``benchmarks/.ooc``), removed at the end.
"""

import argparse
import os
import shutil
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from pncdolfinx import _stack  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]


def peak_rss_mib(reset: bool = False) -> float:
    """The process's peak resident memory (MiB) since the last reset (and reset it)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            peak = int(line.split()[1]) / 1024
    if reset:
        Path("/proc/self/clear_refs").write_text("5")
    return peak


def factor_and_solve(problem, omega):
    """Seconds, MUMPS's allocation (MB) and the step's peak RSS (MiB), and the field."""
    problem.comm.barrier()
    peak_rss_mib(reset=True)
    t0 = time.perf_counter()
    u = problem.solve(omega)
    problem.comm.barrier()
    seconds = time.perf_counter() - t0
    F = problem._lu.ksp.getPC().getFactorMatrix()
    allocated = F.getMumpsInfo(16)
    del F  # (a reference would keep the factor alive after free())
    return seconds, allocated, peak_rss_mib(), u.x.array.copy()


def main() -> None:
    from pncdolfinx.config import load_config, load_study, parse_design
    from pncdolfinx.optimize.convergence import refined
    from pncdolfinx.optimize.evaluate import with_design
    from pncdolfinx.params import omega_hat_from_W
    from pncdolfinx.solvers import lu
    from pncdolfinx.spectrum import DeviceModel

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config", nargs="?", default=str(ROOT / "examples/paper/fig09b_p_drop.toml"))
    p.add_argument("--design", default=str(ROOT / "docs/figures/paper/fig09b-design.txt"))
    p.add_argument("--model", default="remeshed", choices=("remeshed", "p3", "h"))
    p.add_argument("--folder", default=os.environ.get(lu.OUT_OF_CORE_ENV)
                   or str(ROOT / "benchmarks/.ooc"))
    args = p.parse_args()
    comm = MPI.COMM_WORLD
    cfg, opt = load_config(args.config), load_study(args.config, "optimize")
    cfg = refined(with_design(cfg, parse_design(args.design, 0)), args.model)
    model = DeviceModel(cfg, opt.polarization, comm=comm, cache=os.environ.get("PNC_MESH_CACHE"),
                        reference=False)
    omega = float(omega_hat_from_W(opt.W))
    _ = model.device.K, model.device.M  # (assembled first: the steps time the factoring)
    t_in, mb_in, rss_in, u_in = factor_and_solve(model.device, omega)
    model.device.free_factors()
    made = not Path(args.folder).exists()  # (before any rank makes it)
    comm.barrier()
    folder = lu.set_out_of_core(args.folder)
    t_out, mb_out, rss_out, u_out = factor_and_solve(model.device, omega)
    files = sum(f.stat().st_size for f in folder.iterdir() if "_mumps_" in f.name) / 2**20
    model.free()
    lu.set_out_of_core(None)
    err = np.linalg.norm(u_out - u_in) / np.linalg.norm(u_in)
    rows = comm.gather((mb_in, mb_out, rss_in, rss_out, err), root=0)
    if comm.rank == 0:
        print(f"{comm.size} rank(s), {Path(args.config).name} ({args.model}), {model.dofs} dofs, "
              f"W = {opt.W}")
        for r, (a, b, c, d, e) in enumerate(rows):
            print(f"rank {r}: MUMPS allocated {a:6.0f} MB in core, {b:6.0f} MB out of core "
                  f"({b / a:.2f}); peak RSS {c:6.0f} / {d:6.0f} MiB ({d / c:.2f}); "
                  f"field difference {e:.1e}")
        print(f"factor files: {files:.0f} MiB in {folder}")
        print(f"factor + solve: {t_in:.1f} s in core, {t_out:.1f} s out of core "
              f"({t_out / t_in:.2f})")
        if made:
            shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
