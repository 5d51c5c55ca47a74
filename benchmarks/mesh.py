"""Meshing benchmark: the default 21a x 14.7a drop filter, and one cavity remesh.

Prints wall-clock seconds (gmsh model + mesh on rank 0, and the distribution into DOLFINx)
and element counts. A remesh is a new cavity design on the same device, which today rebuilds
the whole model (the condensed evaluator of a later issue will remesh the cavity only).

    .venv/bin/python benchmarks/mesh.py [--n-cols 21 --n-rows 7]
"""

import argparse
import tempfile
import time

import numpy as np

from pncdolfinx import _stack  # noqa: F401
from pncdolfinx.geometry import design as dz
from pncdolfinx.geometry.devices import device_layout
from pncdolfinx.geometry.layouts import drop_filter
from pncdolfinx.meshing import create_mesh
from pncdolfinx.params import Cavity, DeviceConfig, Resolution, Waveguide


def run(cfg: DeviceConfig, cache: str, label: str) -> None:
    layout = device_layout(cfg)
    t0 = time.perf_counter()
    dm = create_mesh(layout, cfg.resolution, cache=cache)
    total = time.perf_counter() - t0
    s = dm.summary()
    print(f"{label:<28s} gmsh {dm.info['seconds']:7.2f} s   total {total:7.2f} s   "
          f"{s['cells']:>8d} triangles {s['vertices']:>8d} vertices   "
          f"holes {len(layout.holes()[0])}   min SICN {s['min_quality_sicn']:.3f}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--n-cols", type=int, default=21)
    p.add_argument("--n-rows", type=int, default=7)
    args = p.parse_args()
    rng = np.random.default_rng(0)
    wg = Waveguide(n_cols=args.n_cols, n_rows=args.n_rows)
    with tempfile.TemporaryDirectory() as cache:
        base = DeviceConfig(waveguide=wg, resolution=Resolution())
        run(base, cache, "default device (all solid)")
        for N in (30, 60):
            d = dz.check_connected(dz.decode(rng.integers(0, 2, dz.gene_count(N)), N),
                                   repair=True)
            cfg = DeviceConfig(waveguide=wg, cavity=Cavity(N=N, design=d))
            run(cfg, cache, f"cavity remesh, N = {N}")
        drop_filter(base)  # the layout alone, for reference
        t0 = time.perf_counter()
        for _ in range(10):
            drop_filter(base)
        print(f"layout construction (pure Python): {(time.perf_counter() - t0) / 10 * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
