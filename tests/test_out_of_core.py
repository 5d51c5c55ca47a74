"""Out-of-core factorizations (MUMPS ICNTL(22)): the same solutions, the factors on disk.

A model too large for memory in core (the P3 in-plane devices) is factored with its
factors in files; these checks hold the out-of-core route to the in-core one on a small
device, and check that it really goes out of core and cleans up after itself.
"""

import numpy as np
import pytest
from conftest import tiny_filter

from pncdolfinx import _stack  # noqa: F401

# isort: split

from petsc4py import PETSc

from pncdolfinx.params import ParameterError
from pncdolfinx.solvers import lu


@pytest.fixture
def in_core_after():
    """Turn out of core off again after the test, whatever it did."""
    yield
    lu.set_out_of_core(None)


def _mumps_files(folder):
    return sorted(p.name for p in folder.iterdir() if "_mumps_" in p.name)


def _factor(problem):
    return problem._lu.ksp.getPC().getFactorMatrix()


@pytest.mark.parametrize("pol", ["sh", "inplane"])
def test_out_of_core_solves_agree_with_in_core(tmp_path, in_core_after, pol):
    """Fluxes and field out of core equal those in core to round-off; files come and go."""
    from pncdolfinx.spectrum import DeviceModel

    model = DeviceModel(tiny_filter(2), pol, cache=tmp_path / "cache")
    ref = model.evaluate(0.55)
    u_ref = model.device.solve(2 * np.pi * 0.55).x.array.copy()
    assert _factor(model.device).getMumpsIcntl(22) == 0
    model.free()

    folder = lu.set_out_of_core(tmp_path / "ooc")
    assert folder == (tmp_path / "ooc").absolute() and folder.is_dir()
    out = model.evaluate(0.55)
    assert _factor(model.device).getMumpsIcntl(22) == 1
    assert _factor(model.reference).getMumpsIcntl(22) == 1
    assert len(_mumps_files(folder)) >= 2, "the device's and the reference's factor files"
    u = model.device.solve(2 * np.pi * 0.55).x.array
    assert np.linalg.norm(u - u_ref) <= 1e-11 * np.linalg.norm(u_ref)
    for key in ("P_in", "P_out", "P_in_ref", "P_out_ref", "cavity_energy"):
        assert out[key] == pytest.approx(ref[key], rel=1e-10, abs=1e-14), key
    model.free()
    assert _mumps_files(folder) == [], "MUMPS deletes a freed factorization's files"

    lu.set_out_of_core(None)
    model.evaluate(0.55)
    assert _factor(model.device).getMumpsIcntl(22) == 0, "off again: back in core"
    model.free()


def test_out_of_core_eigenmodes_agree_with_in_core(tmp_path, in_core_after):
    """The shift-invert factor of the mode solve goes out of core too, to the same modes."""
    from pncdolfinx.spectrum import DeviceModel

    model = DeviceModel(tiny_filter(2), "sh", cache=tmp_path / "cache", reference=False)
    ref = model.modes(0.55, nev=3)
    lu.set_out_of_core(tmp_path / "ooc")
    out = model.modes(0.55, nev=3)
    assert PETSc.Options().getInt("pnc_modes_st_mat_mumps_icntl_22", 0) == 1
    assert len(out) == len(ref)
    for a, b in zip(sorted(out, key=lambda m: m.W.real), sorted(ref, key=lambda m: m.W.real),
                    strict=True):
        assert abs(a.W - b.W) <= 1e-10 * abs(b.W)
    assert _mumps_files(tmp_path / "ooc") == []
    lu.set_out_of_core(None)
    assert PETSc.Options().getInt("pnc_modes_st_mat_mumps_icntl_22", 0) == 0
    model.free()


def test_the_environment_variable_turns_it_on(tmp_path, monkeypatch, in_core_after):
    """``$PNC_OUT_OF_CORE`` is read at the first factorization set up."""
    import scipy.sparse as sp

    monkeypatch.setenv(lu.OUT_OF_CORE_ENV, str(tmp_path / "env-ooc"))
    M, ksp = lu.mumps_lu(sp.eye(50, format="csr") * 2.0)
    assert ksp.getPC().getFactorMatrix().getMumpsIcntl(22) == 1
    assert lu.out_of_core() == (tmp_path / "env-ooc").absolute()
    ksp.destroy()
    M.destroy()


def test_an_unwritable_folder_is_refused_by_name(tmp_path, in_core_after):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    with pytest.raises(ParameterError, match="out-of-core folder .*a-file/ooc: cannot write"):
        lu.set_out_of_core(blocker / "ooc")
    assert lu.out_of_core() is None


def test_a_singular_operator_fails_with_mumps_code_named():
    """A failed factorization names the MUMPS error, not only a PETSc reason number."""
    from mpi4py import MPI

    from pncdolfinx.solvers.harmonic import Factorization

    A = PETSc.Mat().createAIJ(size=(4, 4), nnz=1, comm=MPI.COMM_SELF)
    for i in range(3):
        A.setValue(i, i, 1.0)
    A.setValue(3, 3, 0.0)
    A.assemble()
    lu_ = Factorization(A, MPI.COMM_SELF)
    b, x = A.createVecLeft(), A.createVecRight()
    b.set(1.0)
    with pytest.raises(RuntimeError, match=r"MUMPS error -10, the matrix is numerically "
                                           r"singular; the operator may be singular"):
        lu_.refactor()
        lu_.solve(b, x)


TWO_RANKS = """
import json, sys
sys.path.insert(0, sys.argv[2])  # (conftest)
from pncdolfinx import _stack
from petsc4py import PETSc
from mpi4py import MPI
from pathlib import Path
from conftest import tiny_filter
from pncdolfinx.solvers import lu
from pncdolfinx.spectrum import DeviceModel

tmp = Path(sys.argv[1])
model = DeviceModel(tiny_filter(2), "inplane", comm=MPI.COMM_WORLD, cache=tmp / "cache")
ref = model.evaluate(0.55)
model.free()
folder = lu.set_out_of_core(tmp / "ooc")
out = model.evaluate(0.55)
icntl = model.device._lu.ksp.getPC().getFactorMatrix().getMumpsIcntl(22)
MPI.COMM_WORLD.barrier()
files = sorted(p.name for p in folder.iterdir() if "_mumps_" in p.name)
model.free()
MPI.COMM_WORLD.barrier()
left = sorted(p.name for p in folder.iterdir() if "_mumps_" in p.name)
if MPI.COMM_WORLD.rank == 0:
    print(json.dumps({"ref": ref, "out": out, "icntl": icntl, "files": files, "left": left}))
"""


def test_out_of_core_on_two_ranks(tmp_path):
    """Each rank writes its own part of the factors; the fluxes are the in-core ones."""
    from conftest import ROOT, run_mpi

    got = run_mpi(TWO_RANKS, n=2, args=(str(tmp_path), str(ROOT / "tests")))
    assert got["icntl"] == 1
    assert {f.split("_mumps_")[1][0] for f in got["files"]} == {"0", "1"}, got["files"]
    assert got["left"] == []
    for key in ("P_in", "P_out", "P_in_ref", "P_out_ref"):
        assert got["out"][key] == pytest.approx(got["ref"][key], rel=1e-10), key
