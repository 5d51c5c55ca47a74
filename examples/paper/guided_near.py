r"""Guided modes of the W1 waveguide near one frequency, on a fine k_x grid.

``pnc bands`` computes the supercell's eigenvalues nearest to mid-gap, so a guided branch
close to a gap edge (the in-plane target 0.394831 lies 0.7% above the lower edge) can fall
outside the ``n_modes`` it keeps. This script centres the eigenvalue search on W instead,
and reports every guided mode (outside the projected bulk bands, inside the gap) within
``--window`` of W, and the k_x where a guided branch crosses W.

    .venv/bin/python examples/paper/guided_near.py examples/paper/fig02_bands.toml \
        --polarization inplane --W 0.394831 [-o results/paper/fig02/guided-0.394831.json]

About 2 min on one core (in-plane, 41 k_x points).
"""

import argparse
import json
import sys
from pathlib import Path

from pncdolfinx import _stack  # noqa: F401  (the FEniCSx stack's import order)


def main(argv=None) -> int:
    """Print the guided modes near W and the k_x of each crossing; optionally save JSON."""
    import numpy as np
    from mpi4py import MPI

    from pncdolfinx.bands import _problem, guided_mask, projected_bands, unit_cell_bands
    from pncdolfinx.config import load_config, load_study
    from pncdolfinx.geometry.layouts import unit_cell, waveguide_supercell
    from pncdolfinx.meshing import create_mesh
    from pncdolfinx.params import W_from_omega_hat, omega_hat_from_W

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config")
    p.add_argument("--polarization", default="inplane", choices=("sh", "inplane"))
    p.add_argument("--W", type=float, required=True)
    p.add_argument("--n-kx", type=int, default=41)
    p.add_argument("--kx-range", type=float, nargs=2, default=(0.0, 1.0),
                   metavar=("FROM", "TO"), help="k_x interval in units of pi/a (default 0 1)")
    p.add_argument("--n-ky", type=int, default=13)
    p.add_argument("--n-modes", type=int, default=12)
    p.add_argument("--window", type=float, default=0.02, help="report modes within W +- this")
    p.add_argument("-o", "--output", default=None)
    args = p.parse_args(argv)
    comm = MPI.COMM_WORLD
    cfg = load_config(args.config)
    study = load_study(args.config, "bands")
    pol, W = args.polarization, args.W

    cell = create_mesh(unit_cell(cfg.lattice), cfg.resolution, comm)
    cell_prob = _problem(cell, pol, cfg.material.lam_hat, cfg.resolution.degree)
    gap = max(unit_cell_bands(cell_prob, study).gaps, key=lambda g: g.relative)
    kx = np.pi * np.linspace(*args.kx_range, args.n_kx)
    projected = projected_bands(cell_prob, kx, args.n_ky, study.n_bands)

    sc = create_mesh(waveguide_supercell(cfg.lattice, cfg.waveguide), cfg.resolution, comm)
    prob = _problem(sc, pol, cfg.material.lam_hat, cfg.resolution.degree)
    shift = float(omega_hat_from_W(W)) ** 2
    guided = []  # per k_x: the guided W near the target
    for i, k in enumerate(kx):
        modes = np.sort(W_from_omega_hat(prob.solve((k, 0.0), args.n_modes, shift=shift)))
        ok = guided_mask(modes[None], projected[i:i + 1], gap)[0]
        near = [float(m) for m in modes[ok] if abs(m - W) <= args.window]
        guided.append(near)
        if comm.rank == 0:
            print(f"k_x = {k / np.pi:.3f} pi: searched {modes.min():.5f}..{modes.max():.5f}; "
                  f"guided near W: {', '.join(f'{m:.6f}' for m in near) or 'none'}",
                  flush=True)
    crossings = []  # k_x intervals where a guided mode passes W (adjacent points, both guided)
    for i in range(len(kx) - 1):
        for a in guided[i]:
            for b in guided[i + 1]:
                if (a - W) * (b - W) <= 0 and abs(a - b) < args.window:
                    crossings.append([float(kx[i] / np.pi), float(kx[i + 1] / np.pi), a, b])
    if comm.rank == 0:
        print(f"{pol} gap {gap.lower:.5f}..{gap.upper:.5f}; W = {W}: "
              + (f"{len(crossings)} crossing(s) at k_x/pi in "
                 + "; ".join(f"[{c[0]:.3f}, {c[1]:.3f}]" for c in crossings)
                 if crossings else "no guided branch crosses W"))
        if args.output:
            Path(args.output).parent.mkdir(parents=True, exist_ok=True)
            Path(args.output).write_text(json.dumps(
                {"polarization": pol, "W": W, "gap": [gap.lower, gap.upper],
                 "kx_over_pi": (kx / np.pi).tolist(), "guided_near": guided,
                 "crossings": crossings}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
