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


@pytest.fixture(scope="session")
def mesh_cache(tmp_path_factory):
    """A mesh cache folder shared by the tests of one session."""
    return tmp_path_factory.mktemp("meshes")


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
