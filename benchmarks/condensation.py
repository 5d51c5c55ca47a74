"""Condensation benchmark: the exterior's one-off set-up with L D L^T against LU, in one run.

The condensed and pixel evaluators factor the fixed exterior once per frequency and solve
its Gamma columns (``CondensedEvaluator._precompute``). The exterior operator is complex
symmetric, so the package factors it as L D L^T; this script measures what that saves
against the general LU (the previous set-up), each variant in its own process on a fresh
cache: the time of the condensation and the process's peak memory, and the largest
difference of the Schur complement S between them. Run it with nothing else on the
machine.

    .venv/bin/python benchmarks/condensation.py [--small] [--polarizations sh inplane]
        [--config examples/paper/fig09b_p_drop.toml] [--grid 60]

The default is the paper's 21a x 14.7a drop filter at the target of Fig. 9b with the 60 x 60
pixel grid's boundary (an in-plane exterior of about 1e6 dofs, several GB); ``--small`` a
9 x 3 cell device at the SH and P targets of Figs. 3b and 9b (seconds).
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time

TARGET = {"sh": 0.6263142, "inplane": 0.5243017}


def device(config: str | None):
    """The config's device and its [optimize] target W; the small 9 x 3 device without one."""
    from pncdolfinx.config import load_config, load_study
    from pncdolfinx.params import PML, Cavity, DeviceConfig, Waveguide

    if config is None:
        return DeviceConfig(waveguide=Waveguide(n_cols=9, n_rows=3), cavity=Cavity(N=30, H=1),
                            pml=PML(left=6, right=6, bottom=1, top=1)), None
    return load_config(config), load_study(config, "optimize").W


def child(variant: str, pol: str, config: str | None, grid: int) -> None:
    """One condensation on a fresh cache; prints its seconds, peak RSS and S's checksum."""
    import resource

    import numpy as np

    from pncdolfinx import _stack  # noqa: F401
    from pncdolfinx.optimize import condensed
    from pncdolfinx.solvers import lu

    if variant == "LU":
        lu.is_symmetric = lambda A, rtol=1e-12: False
    timing = {}
    inner = condensed.CondensedEvaluator._precompute

    def timed(self, *a, **kw):
        t0 = time.perf_counter()
        inner(self, *a, **kw)
        timing["seconds"] = time.perf_counter() - t0

    condensed.CondensedEvaluator._precompute = timed
    cfg, W = device(config)
    with tempfile.TemporaryDirectory() as cache:
        ev = condensed.CondensedEvaluator(cfg, pol, W or TARGET[pol], cache=cache,
                                          segments_per_pixel=grid // cfg.cavity.N)
    out = tempfile.NamedTemporaryFile(suffix=".npy", delete=False).name
    np.save(out, ev.S)
    print(json.dumps({"variant": variant, "factorization": ev.precompute_factorization,
                      "dofs": ev.n_ext, "gamma": len(ev.gamma), "seconds": timing["seconds"],
                      "peak_MiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                      "S": out}))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--small", action="store_true")
    p.add_argument("--polarizations", nargs="+", default=["sh", "inplane"])
    p.add_argument("--config", default="examples/paper/fig09b_p_drop.toml",
                   help="device and target W (its [optimize] table); e.g. "
                        "examples/paper/fig11_lr_p_drop.toml for the locally resonant one")
    p.add_argument("--grid", type=int, default=60)
    p.add_argument("--child", nargs=2, metavar=("VARIANT", "POL"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        child(*args.child, None if args.small else args.config, args.grid)
        return
    import numpy as np

    for pol in args.polarizations:
        runs = {}
        for variant in ("LU", "LDLT"):
            cmd = [sys.executable, __file__, "--child", variant, pol, "--config", args.config,
                   "--grid", str(args.grid), *(["--small"] if args.small else [])]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
            if proc.returncode or not lines:
                sys.exit(f"{variant} {pol} failed:\n{proc.stderr[-3000:]}")
            runs[variant] = json.loads(lines[-1])
        a, b = runs["LU"], runs["LDLT"]
        SA, SB = np.load(a["S"]), np.load(b["S"])
        print(f"{pol}: exterior {a['dofs']:,} dofs, Gamma {a['gamma']} dofs "
              f"({'the small device' if args.small else args.config})")
        print(f"  LU      : condensation {a['seconds']:7.1f} s, process peak "
              f"{a['peak_MiB']:8.0f} MiB")
        print(f"  LDL^T   : condensation {b['seconds']:7.1f} s, process peak "
              f"{b['peak_MiB']:8.0f} MiB  ({b['factorization']})")
        print(f"  ratio   : time {a['seconds'] / b['seconds']:.2f}x faster, peak memory "
              f"{a['peak_MiB'] / b['peak_MiB']:.2f}x lower; "
              f"max |S_LU - S_LDLT| / max |S| = {abs(SA - SB).max() / abs(SA).max():.1e}")


if __name__ == "__main__":
    main()
