"""Band-structure benchmark: time per k-point and dofs, SH and in-plane, default resolution.

Unit cell (calibrated r/a, P2 on the default mesh) along Gamma-X-M-Gamma, and the W1
waveguide supercell (1 x 14.7 cells) at a few k_x with modes targeted at mid-gap.

    .venv/bin/python benchmarks/bands.py            # or: mpiexec -n 2 .venv/bin/python ...
"""

import tempfile
import time

import numpy as np
from mpi4py import MPI

from pncdolfinx import _stack  # noqa: F401
from pncdolfinx.geometry.layouts import unit_cell, waveguide_supercell
from pncdolfinx.meshing import create_mesh
from pncdolfinx.params import DeviceConfig
from pncdolfinx.solvers.bloch import BlochProblem, band_structure, high_symmetry_path


def main() -> None:
    comm = MPI.COMM_WORLD
    cfg = DeviceConfig()
    say = print if comm.rank == 0 else (lambda *a, **k: None)
    say(f"ranks {comm.size}, r/a = {cfg.lattice.r_over_a}, resolution {cfg.resolution}")
    with tempfile.TemporaryDirectory() as cache:
        cache = comm.bcast(cache)
        cell = create_mesh(unit_cell(cfg.lattice), cfg.resolution, comm, cache=cache)
        guide = create_mesh(waveguide_supercell(cfg.lattice, cfg.waveguide), cfg.resolution,
                            comm, cache=cache)
        ks, _, _ = high_symmetry_path(("G", "X", "M", "G"), 10)
        for pol in ("sh", "inplane"):
            t0 = time.perf_counter()
            prob = BlochProblem(cell.mesh, polarization=pol, lam_hat=cfg.material.lam_hat,
                                degree=cfg.resolution.degree)
            setup = time.perf_counter() - t0
            band_structure(prob, ks[:2], 8)  # warm-up (form compilation, solver set-up)
            t0 = time.perf_counter()
            band_structure(prob, ks, 8)
            per_k = (time.perf_counter() - t0) / len(ks)
            say(f"unit cell  {pol:8s} dofs {prob.A.getSize()[0]:7d}  set-up {setup:6.2f} s  "
                f"{per_k * 1e3:8.1f} ms per k-point (8 bands, {len(ks)} k)")
            t0 = time.perf_counter()
            sprob = BlochProblem(guide.mesh, polarization=pol, lam_hat=cfg.material.lam_hat,
                                 degree=cfg.resolution.degree)
            setup = time.perf_counter() - t0
            mid = (2 * np.pi * 0.5) ** 2
            kx = np.linspace(0.2, 1.0, 4) * np.pi
            t0 = time.perf_counter()
            for k in kx:
                sprob.solve((k, 0.0), 12, shift=mid)
            per_k = (time.perf_counter() - t0) / len(kx)
            say(f"supercell  {pol:8s} dofs {sprob.A.getSize()[0]:7d}  set-up {setup:6.2f} s  "
                f"{per_k * 1e3:8.1f} ms per k-point (12 modes at mid-gap)")


if __name__ == "__main__":
    main()
