"""Harmonic-solve benchmark: the default SH and P drop filters (21a x 14.7a + PML).

Prints dofs, assembly time (K and M, once per mesh), the first factorization (with the MUMPS
analysis), later per-frequency factorization + solve times, flux evaluation, and the peak
memory of the process (ru_maxrss, per rank).

    .venv/bin/python benchmarks/harmonic.py [--polarizations sh inplane] [--n 3]
    mpiexec -n 2 .venv/bin/python benchmarks/harmonic.py
"""

import argparse
import resource
import tempfile
import time

from mpi4py import MPI

from pncdolfinx import _stack  # noqa: F401
from pncdolfinx.geometry.devices import device_layout
from pncdolfinx.meshing import create_mesh
from pncdolfinx.params import DeviceConfig, omega_hat_from_W
from pncdolfinx.solvers.harmonic import HarmonicProblem

TARGETS = {"sh": 0.6263142, "inplane": 0.5243017}


def peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--polarizations", nargs="*", default=["sh", "inplane"])
    p.add_argument("--n", type=int, default=3, help="frequencies after the first")
    args = p.parse_args()
    comm = MPI.COMM_WORLD
    say = print if comm.rank == 0 else (lambda *a, **k: None)
    cfg = DeviceConfig()
    with tempfile.TemporaryDirectory() as cache:
        cache = comm.bcast(cache)
        t0 = time.perf_counter()
        dm = create_mesh(device_layout(cfg), cfg.resolution, comm, cache=cache)
        say(f"ranks {comm.size}; mesh {dm.mesh.topology.index_map(2).size_global} triangles "
            f"in {time.perf_counter() - t0:.1f} s")
        for pol in args.polarizations:
            t0 = time.perf_counter()
            hp = HarmonicProblem(dm, polarization=pol, lam_hat=cfg.material.lam_hat,
                                 pml=cfg.pml, degree=cfg.resolution.degree)
            t_asm = time.perf_counter() - t0
            dofs = hp.V.dofmap.index_map.size_global * hp.V.dofmap.index_map_bs
            W0 = TARGETS[pol]
            t0 = time.perf_counter()
            u = hp.solve(omega_hat_from_W(W0))
            t_first = time.perf_counter() - t0
            times = []
            for k in range(args.n):
                t0 = time.perf_counter()
                u = hp.solve(omega_hat_from_W(W0 * (1 + 1e-4 * (k + 1))))
                times.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            om = omega_hat_from_W(W0)
            hp.line_flux(u, om, "gamma_in")
            hp.line_flux(u, om, "gamma_out")
            hp.area_flux(u, om, "sigma_out")
            t_flux = time.perf_counter() - t0
            mem = comm.allreduce(peak_mib(), op=MPI.MAX)
            say(f"{pol:8s} dofs {dofs:8d}  assembly K, M {t_asm:6.2f} s  first factor+solve "
                f"{t_first:6.2f} s  per frequency {sum(times) / len(times):6.2f} s  "
                f"fluxes {t_flux:5.2f} s  peak memory {mem:7.0f} MiB/rank")


if __name__ == "__main__":
    main()
