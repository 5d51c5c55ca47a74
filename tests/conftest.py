"""Shared fixtures: a per-session mesh cache, and helpers to run scripts under mpiexec."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pncdolfinx import _stack  # noqa: F401  (dolfinx_solver before dolfinx)

ROOT = Path(__file__).resolve().parents[1]


#: The suite's longest tests (450, 380 and 260 s of CI's last rehearsal, on 2 workers),
#: by node id. They run first: last in collection order, the longest ran alone at the end
#: of the run while the other worker idled (that rehearsal: 111 min of CPU in 63 min of
#: 2 cores, set-up included).
LONGEST = ("tests/test_sidebands.py::test_convergence_of_a_design_over_models",
           "tests/test_optimize.py::test_real_optimization_lowers_the_output_energy",
           "tests/test_pixels.py::test_pixel_and_gmsh_cavities_agree_within_discretisation"
           "[inplane]")


def pytest_collection_modifyitems(config, items):
    """Move the :data:`LONGEST` tests to the front (the same order on every worker)."""
    rank = {nodeid: k for k, nodeid in enumerate(LONGEST)}
    items.sort(key=lambda item: rank.get(item.nodeid, len(LONGEST)))  # (stable)


@pytest.fixture(scope="session")
def mesh_cache(tmp_path_factory):
    """A mesh cache folder shared by the tests of one run (and by its xdist workers).

    Cache entries are written under per-process names and renamed into place, so workers
    building the same entry at once do not collide.
    """
    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        return tmp_path_factory.mktemp("meshes")
    shared = tmp_path_factory.getbasetemp().parent / "meshes"
    shared.mkdir(exist_ok=True)
    return shared


#: The smallest drop filter (5 x 5 cells with 2-cell PMLs, h_bulk = 0.25a, 5e4 dofs), as
#: config tables: the one source of :func:`tiny_filter` and :func:`tiny_optimize_toml`.
TINY = {"waveguide": {"n_rows": 2, "n_cols": 5},
        "pml": {"left": 2, "right": 2, "bottom": 1, "top": 1},
        "ports": {"source_x": 0.5, "gamma_in_x": 1.5, "gamma_out_x": 1.5,
                  "sigma_length": 1.0},
        "resolution": {"h_bulk": 0.25}}


def tiny_filter(N: int = 2, design=None):
    """The :data:`TINY` device with an N x N cavity at H = 1.

    For checks that hold on any device (exact gradients, algebraic identities): its
    cavity leaks (the filled cell's mode has Q ~ 60), and a solve takes a fraction of the
    small optimization device's.
    """
    from dataclasses import replace

    from pncdolfinx.config import config_from_dict

    cfg = config_from_dict({**TINY, "cavity": {"N": N, "H": 1}}, source="TINY")
    return cfg if design is None else replace(cfg, cavity=replace(cfg.cavity,
                                                                  design=design))


def small_optimize_toml(N: int, optimize: str, *, resolution: str = "") -> str:
    """Config of the small optimization test device (9 x 7 cells, h_bulk = 0.2a).

    Args:
        N: the cavity's pixels per side.
        optimize: the lines of the ``[optimize]`` table.
        resolution: extra lines of the ``[resolution]`` table.
    """
    return f"""
[waveguide]
n_rows = 3
n_cols = 9
[cavity]
N = {N}
H = 1
[pml]
left = 6
right = 6
bottom = 1
top = 1
[resolution]
h_bulk = 0.2
{resolution}
[optimize]
{optimize}
"""


def tiny_optimize_toml(N: int, optimize: str) -> str:
    """Config of :func:`tiny_filter` with an ``[optimize]`` table.

    For the robustness checks of ``pnc optimize`` (kills, resumes, caches), which hold on
    any device.
    """
    tables = {**TINY, "cavity": {"N": N, "H": 1}}
    body = "".join(f"[{name}]\n" + "".join(f"{k} = {v}\n" for k, v in table.items())
                   for name, table in tables.items())
    return f"\n{body}[optimize]\n{optimize}\n"


def mpiexec():
    """Path of the mpiexec that belongs to this Python's MPI (the venv's MPICH)."""
    cand = Path(sys.executable).with_name("mpiexec")
    return str(cand) if cand.exists() else shutil.which("mpiexec")


def run_mpi(script: str, n: int = 2, timeout: float = 300.0, args=()):
    """Run a Python snippet on ``n`` ranks and return the JSON printed by rank 0."""
    exe = mpiexec()
    if exe is None:
        pytest.skip("mpiexec not found")
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    proc = subprocess.run([exe, "-n", str(n), sys.executable, "-c", script, *args],
                          capture_output=True, text=True, timeout=timeout, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert lines, proc.stdout[-2000:]
    return json.loads(lines[-1])
