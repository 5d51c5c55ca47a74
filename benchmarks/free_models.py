"""Memory of one model after another, as examples/paper/converge.py solves them.

Builds the remeshed model (P2) of a paper config's committed design, solves it once (its
factors are the sweep's memory), frees it and drops it, then builds and solves the P3
model. Prints, per rank, the resident memory (current, from /proc, not the peak) at each
step and the share of the first model's memory that ``DeviceModel.free`` gave back: what
the P3 model is built beside. A Linux-only measurement.

    mpiexec -n 2 .venv/bin/python benchmarks/free_models.py [CONFIG] [--design FILE]

Default: the Fig. 14a SH filter (1.24e6 dofs on P2, 2.7e6 on P3: about 6 min on 2 ranks,
up to 18 GB); use the mesh cache (``PNC_MESH_CACHE``) to leave meshing out.
"""

import argparse
import gc
import os
import time
from pathlib import Path

from mpi4py import MPI

from pncdolfinx import _stack  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]


def rss_mib() -> float:
    """The process's resident memory now (MiB)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main() -> None:
    from pncdolfinx.config import load_config, load_study, parse_design
    from pncdolfinx.optimize.convergence import refined
    from pncdolfinx.optimize.evaluate import with_design
    from pncdolfinx.spectrum import DeviceModel

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config", nargs="?", default=str(ROOT / "examples/paper/fig14a_lr_sh_drop.toml"))
    p.add_argument("--design", default=str(ROOT / "docs/figures/paper/fig14a-design.txt"))
    args = p.parse_args()
    comm = MPI.COMM_WORLD
    cfg, opt = load_config(args.config), load_study(args.config, "optimize")
    cfg = with_design(cfg, parse_design(args.design, 0))
    cache = os.environ.get("PNC_MESH_CACHE")
    rows = [("start", rss_mib())]
    t0 = time.perf_counter()
    model = DeviceModel(refined(cfg, "remeshed"), opt.polarization, comm=comm, cache=cache)
    dofs = model.dofs
    model.evaluate(opt.W)
    rows.append((f"P2 solved ({dofs} dofs)", rss_mib()))
    model.free()
    del model
    gc.collect()
    rows.append(("P2 freed and dropped", rss_mib()))
    model = DeviceModel(refined(cfg, "p3"), opt.polarization, comm=comm, cache=cache)
    dofs = model.dofs
    model.evaluate(opt.W)
    rows.append((f"P3 solved ({dofs} dofs)", rss_mib()))
    seconds = time.perf_counter() - t0
    table = comm.gather(rows, root=0)
    if comm.rank == 0:
        print(f"{comm.size} rank(s), {Path(args.config).name}, {seconds:.0f} s")
        for r, rows_r in enumerate(table):
            print(f"rank {r}:")
            for what, mib in rows_r:
                print(f"  {what:32s} {mib:9.0f} MiB")
            start, held, freed = (m for _, m in rows_r[:3])
            print(f"  given back by free(): {held - freed:.0f} of {held - start:.0f} MiB "
                  f"({100 * (held - freed) / (held - start):.0f}%)")


if __name__ == "__main__":
    main()
