"""Tests of the Bloch eigen-solver (pncdolfinx.solvers.bloch)."""

from __future__ import annotations

import inspect
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from pncdolfinx import _stack  # noqa: F401

# isort: split
import dolfinx
import dolfinx.io.gmsh
from mpi4py import MPI
from petsc4py import PETSc

from pncdolfinx.solvers.bloch import (
    BlochProblem,
    band_structure,
    high_symmetry_path,
    path_coordinate,
)

LAM_HAT = 85.502 / 72.835  # default silicon, lambda / mu
C_L = np.sqrt(LAM_HAT + 2.0)  # c_l / c_t
MPIEXEC = Path(sys.executable).parent / "mpiexec"
_G = 2.0 * np.pi * np.array([(m, n) for m in range(-5, 6) for n in range(-5, 6)], dtype=float)


def free_space_bands(k, polarization: str, nev: int) -> np.ndarray:
    """Folded free-space dispersion of the empty unit cell (period 1)."""
    q = np.linalg.norm(np.asarray(k, dtype=float) + _G, axis=1)
    w = q if polarization == "sh" else np.concatenate([q, C_L * q])
    return np.sort(w)[:nev]


def square(n: int, lo: float = -0.5) -> dolfinx.mesh.Mesh:
    return dolfinx.mesh.create_rectangle(MPI.COMM_WORLD, [[lo, lo], [lo + 1.0, lo + 1.0]], [n, n])


def _hole_cell(comm, radius: float = 0.3, h: float = 0.06, order: int = 2):
    """Unit cell [-0.5, 0.5]^2 minus a disc, periodic gmsh mesh of geometric order ``order``."""
    import gmsh

    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    try:
        if comm.rank == 0:
            gmsh.model.add("cell")
            occ = gmsh.model.occ
            square_tag = occ.addRectangle(-0.5, -0.5, 0.0, 1.0, 1.0)
            disc = occ.addDisk(0.0, 0.0, 0.0, radius, radius)
            solid, _ = occ.cut([(2, square_tag)], [(2, disc)])
            occ.synchronize()
            e = 1e-6

            def side(x0, y0, x1, y1):
                ents = gmsh.model.getEntitiesInBoundingBox(x0 - e, y0 - e, -e, x1 + e, y1 + e, e, 1)
                assert len(ents) == 1, ents
                return ents[0][1]

            left, right = side(-0.5, -0.5, -0.5, 0.5), side(0.5, -0.5, 0.5, 0.5)
            bottom, top = side(-0.5, -0.5, 0.5, -0.5), side(-0.5, 0.5, 0.5, 0.5)
            tx = [1, 0, 0, 1, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
            ty = [1, 0, 0, 0, 0, 1, 0, 1, 0, 0, 1, 0, 0, 0, 0, 1]
            gmsh.model.mesh.setPeriodic(1, [right], [left], tx)
            gmsh.model.mesh.setPeriodic(1, [top], [bottom], ty)
            gmsh.model.addPhysicalGroup(2, [tag for _, tag in solid], 1)
            gmsh.option.setNumber("Mesh.CharacteristicLengthMin", h)
            gmsh.option.setNumber("Mesh.CharacteristicLengthMax", h)
            gmsh.model.mesh.generate(2)
            gmsh.model.mesh.setOrder(order)
        mesh_data = dolfinx.io.gmsh.model_to_mesh(gmsh.model, comm, 0, gdim=2)
    finally:
        gmsh.finalize()
    return mesh_data


@pytest.fixture(scope="module")
def hole_cell():
    return _hole_cell(MPI.COMM_WORLD)


@pytest.fixture(scope="module")
def hole_problems(hole_cell):
    return {
        pol: BlochProblem(hole_cell.mesh, polarization=pol, lam_hat=LAM_HAT)
        for pol in ("sh", "inplane")
    }


# --------------------------------------------------------------------------- empty cell
@pytest.mark.parametrize("polarization", ["sh", "inplane"])
def test_empty_cell_matches_folded_free_space(polarization):
    prob = BlochProblem(square(24), polarization=polarization, lam_hat=LAM_HAT)
    ks, _, _ = high_symmetry_path(("G", "X", "M", "G"), 2)
    nev = 8
    bands = band_structure(prob, ks, nev)
    assert bands.shape == (len(ks), nev)
    for k, w in zip(ks, bands, strict=True):
        ex = free_space_bands(k, polarization, nev)
        nz = ex > 1e-8
        np.testing.assert_allclose(w[nz], ex[nz], rtol=1e-4)
        assert np.all(w[~nz] < 1e-5)


@pytest.mark.parametrize("polarization", ["sh", "inplane"])
def test_convergence_rate_p2(polarization):
    k = np.array([1.0, 0.3])
    hs, errs = [], []
    for n in (4, 8, 16):
        prob = BlochProblem(square(n, lo=0.0), polarization=polarization, lam_hat=LAM_HAT)
        w = prob.solve(k, 4)
        ex = free_space_bands(k, polarization, 4)
        hs.append(1.0 / n)
        errs.append(np.max(np.abs(w - ex) / ex))
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 3.7 < slope < 4.5, (slope, errs)


def test_x_only_periodic_strip_sh():
    """Strip periodic in x, traction free at y = 0, 1: omega = sqrt((kx + 2 pi m)^2 + (n pi)^2)."""
    prob = BlochProblem(square(16, lo=0.0), polarization="sh", lam_hat=LAM_HAT, periodic=("x",))
    kx = 0.7
    m, n = np.meshgrid(np.arange(-4, 5), np.arange(0, 8))
    ex = np.sort(np.hypot(kx + 2 * np.pi * m, n * np.pi).ravel())[:8]
    w = prob.solve(kx, 8)  # scalar k is kx for a cell periodic in x only
    np.testing.assert_allclose(w, ex, rtol=1e-3)
    np.testing.assert_allclose(prob.solve((kx, 0.0), 8), w, rtol=1e-12)
    assert prob.solve(0.0, 1)[0] < 1e-5


@pytest.mark.parametrize(("polarization", "n_zero"), [("sh", 1), ("inplane", 2)])
@pytest.mark.parametrize("periodic", [("x", "y"), ("x",)])
def test_zero_modes_at_gamma(polarization, n_zero, periodic):
    prob = BlochProblem(square(6), polarization=polarization, lam_hat=LAM_HAT, periodic=periodic)
    w = prob.solve((0.0, 0.0), n_zero + 2)
    assert np.all(w[:n_zero] < 1e-5), w
    assert np.all(w[n_zero:] > 1.0), w


# --------------------------------------------------------------------------- operators
@pytest.mark.parametrize("polarization", ["sh", "inplane"])
def test_reduced_operators_hermitian_and_equal_to_PhAP(polarization):
    prob = BlochProblem(square(5), polarization=polarization, lam_hat=LAM_HAT)
    k = np.array([0.9, -2.3])
    P = prob.prolongation(k)
    PH = P.duplicate(copy=True)
    PH.hermitianTranspose()  # in place
    slaves = prob._inactive  # decoupled rows (owned part)
    r0, r1 = P.getOwnershipRange()
    for full, red in zip((prob.A, prob.B), prob.operators(k), strict=True):
        RH = red.duplicate(copy=True)
        RH.hermitianTranspose()
        RH.axpy(-1.0, red, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
        assert RH.norm() <= 1e-13 * red.norm()
        # against an explicit sparse triple product P^H A P
        ref = PH.matMatMult(full, P)
        diff = red.duplicate(copy=True)
        diff.axpy(-1.0, ref, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
        d = diff.getDiagonal()
        d.array[~slaves] = 0.0
        d.scale(-1.0)
        diff.setDiagonal(d, addv=PETSc.InsertMode.ADD_VALUES)  # remove the c * I_S part
        assert diff.norm() <= 1e-13 * red.norm()
        assert r1 - r0 == len(slaves)
    # A is real, so A(-k) = conj(A(k))
    Ap, Am = prob.operators(k)[0], prob.operators(-k)[0]
    Am.conjugate()
    Am.axpy(-1.0, Ap)
    assert Am.norm() <= 1e-13 * Ap.norm()
    assert prob.num_slaves == prob.V.dofmap.index_map_bs * (2 * 5 * 2 + 1)


def test_eigenvector_is_plane_wave_and_bloch_periodic():
    """Lowest SH mode of the empty cell is exp(i k.x): fixes the sign convention."""
    prob = BlochProblem(square(12, lo=0.0), polarization="sh", lam_hat=LAM_HAT)
    k = np.array([1.3, 0.4])
    w, modes = prob.solve(k, 3, return_vectors=True)
    assert len(modes) == 3
    u = modes[0].x.array
    x = prob.V.tabulate_dof_coordinates()[:, :2]
    ratio = u / np.exp(1j * x @ k)
    assert np.max(np.abs(ratio - ratio.mean())) < 1e-3 * np.abs(ratio.mean())
    # slave values are exactly phase * master values, e.g. x = 1 vs x = 0 at equal y
    right, left = np.isclose(x[:, 0], 1.0), np.isclose(x[:, 0], 0.0)
    for i in np.flatnonzero(right & (x[:, 1] < 0.999)):
        j = np.flatnonzero(left & np.isclose(x[:, 1], x[i, 1]))[0]
        assert abs(u[i] - np.exp(1j * k[0]) * u[j]) < 1e-12 * np.abs(u).max()
    # B-normalized
    bu = prob.B.createVecLeft()
    prob.B.mult(modes[1].x.petsc_vec, bu)
    assert abs(bu.dot(modes[1].x.petsc_vec) - 1.0) < 1e-10
    np.testing.assert_allclose(w, prob.solve(k, 3), rtol=1e-12)


def test_solver_reuse_across_k_matches_fresh_problem():
    mesh = square(6)
    a = BlochProblem(mesh, polarization="inplane", lam_hat=LAM_HAT)
    a.solve((0.3, 0.1), 6)
    a.solve((np.pi, np.pi), 10)
    w_reused = a.solve((2.0, 0.5), 6)
    w_fresh = BlochProblem(mesh, polarization="inplane", lam_hat=LAM_HAT).solve((2.0, 0.5), 6)
    np.testing.assert_allclose(w_reused, w_fresh, rtol=1e-10)


# --------------------------------------------------------------------------- hole cell
def test_hole_cell_mesh_is_curved(hole_cell):
    assert hole_cell.mesh.geometry.cmaps[0].degree == 2
    assert hole_cell.cell_tags is not None


@pytest.mark.parametrize("polarization", ["sh", "inplane"])
def test_hole_cell_symmetry(hole_problems, polarization):
    prob = hole_problems[polarization]
    k = np.array([1.1, 0.4])
    nev = 8
    w = prob.solve(k, nev)
    # C4v of the cell: equal up to the (asymmetric) discretization, ~1e-5 here
    for kk in ((k[1], k[0]), (-k[0], k[1]), (k[0], -k[1]), (-k[1], k[0])):
        np.testing.assert_allclose(prob.solve(kk, nev), w, rtol=1e-4)
    # time reversal k -> -k is exact for any mesh
    np.testing.assert_allclose(prob.solve(-k, nev), w, rtol=1e-9)
    assert np.all(np.diff(w) >= 0)


@pytest.mark.parametrize(("polarization", "n_zero"), [("sh", 1), ("inplane", 2)])
def test_hole_cell_zero_modes(hole_problems, polarization, n_zero):
    w = hole_problems[polarization].solve((0.0, 0.0), n_zero + 1)
    assert np.all(w[:n_zero] < 1e-5) and w[n_zero] > 1.0


def test_hole_cell_solid_tags_equivalent(hole_cell, hole_problems):
    prob = BlochProblem(
        hole_cell.mesh,
        polarization="sh",
        lam_hat=LAM_HAT,
        cell_tags=hole_cell.cell_tags,
        solid_tags=[1],
    )
    assert prob.num_decoupled == prob.num_slaves
    k = (np.pi, 0.5)
    np.testing.assert_allclose(prob.solve(k, 5), hole_problems["sh"].solve(k, 5), rtol=1e-10)


def test_void_cells_are_decoupled():
    """Solid only in x < 1/2 of a periodic cell: a free slab periodic in y.

    SH bands sqrt((ky + 2 pi n)^2 + (2 pi m)^2), independent of kx.
    """
    mesh = square(16, lo=0.0)
    tdim = mesh.topology.dim
    n_cells = mesh.topology.index_map(tdim).size_local
    cells = np.arange(n_cells, dtype=np.int32)
    mid = dolfinx.mesh.compute_midpoints(mesh, tdim, cells)
    tags = dolfinx.mesh.meshtags(
        mesh, tdim, cells, np.where(mid[:, 0] < 0.5, 1, 2).astype(np.int32)
    )
    prob = BlochProblem(mesh, polarization="sh", lam_hat=LAM_HAT, cell_tags=tags, solid_tags=[1])
    assert prob.num_decoupled > prob.num_slaves
    ky = 0.4
    m, n = np.meshgrid(np.arange(0, 6), np.arange(-4, 5))
    ex = np.sort(np.hypot(2 * np.pi * m, ky + 2 * np.pi * n).ravel())[:6]
    for kx in (0.0, 1.3, np.pi):
        np.testing.assert_allclose(prob.solve((kx, ky), 6), ex, rtol=5e-4)


_MPI_DRIVER = """
import json
import sys

import numpy as np

from pncdolfinx import _stack  # noqa: F401

import dolfinx.io.gmsh
from mpi4py import MPI

from pncdolfinx.solvers.bloch import BlochProblem

{builder}

md = _hole_cell(MPI.COMM_WORLD)
out = {{}}
for pol in ("sh", "inplane"):
    prob = BlochProblem(md.mesh, polarization=pol, lam_hat={lam})
    out[pol] = [prob.solve(k, 8).tolist() for k in {ks}]
if MPI.COMM_WORLD.rank == 0:
    with open(sys.argv[1], "w") as f:
        json.dump(out, f)
"""


@pytest.mark.mpi
def test_hole_cell_parallel_matches_serial(tmp_path, hole_problems):
    ks = [(1.1, 0.4), (np.pi, np.pi), (np.pi, 0.0)]
    script = tmp_path / "bloch_mpi.py"
    script.write_text(
        _MPI_DRIVER.format(
            builder=textwrap.dedent(inspect.getsource(_hole_cell)), lam=repr(LAM_HAT), ks=ks
        )
    )
    result = tmp_path / "out.json"
    proc = subprocess.run(
        [str(MPIEXEC), "-n", "2", sys.executable, str(script), str(result)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    par = json.loads(result.read_text())
    for pol, prob in hole_problems.items():
        assert prob.comm.size == 1
        ser = np.array([prob.solve(k, 8) for k in ks])
        np.testing.assert_allclose(np.array(par[pol]), ser, rtol=1e-8)


# --------------------------------------------------------------------------- k-path
def test_high_symmetry_path():
    ks, labels, ticks = high_symmetry_path(("G", "X", "M", "G"), 4)
    assert ks.shape == (13, 2) and labels == ["G", "X", "M", "G"]
    np.testing.assert_array_equal(ticks, [0, 4, 8, 12])
    np.testing.assert_allclose(ks[ticks], [[0, 0], [np.pi, 0], [np.pi, np.pi], [0, 0]])
    s = path_coordinate(ks)
    np.testing.assert_allclose(s[ticks], [0, np.pi, 2 * np.pi, (2 + np.sqrt(2)) * np.pi])


# --------------------------------------------------------------------------- bad input
def test_bad_input():
    mesh = square(3)
    with pytest.raises(ValueError, match="unknown polarization"):
        BlochProblem(mesh, polarization="pressure", lam_hat=LAM_HAT)
    with pytest.raises(ValueError, match="periodic must be a subset"):
        BlochProblem(mesh, polarization="sh", lam_hat=LAM_HAT, periodic=("z",))
    with pytest.raises(ValueError, match="degree"):
        BlochProblem(mesh, polarization="sh", lam_hat=LAM_HAT, degree=0)
    with pytest.raises(ValueError, match="lam_hat"):
        BlochProblem(mesh, polarization="inplane", lam_hat=-1.5)
    with pytest.raises(ValueError, match="solid_tags needs cell_tags"):
        BlochProblem(mesh, polarization="sh", lam_hat=LAM_HAT, solid_tags=[1])
    prob = BlochProblem(mesh, polarization="sh", lam_hat=LAM_HAT, degree=1)
    with pytest.raises(ValueError, match="nev must be between"):
        prob.solve((0.0, 0.0), 0)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        prob.solve((0.0, 0.0, 1.0), 2)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        prob.solve(0.5, 2)
    with pytest.raises(ValueError, match="finite"):
        prob.solve((np.nan, 0.0), 2)
    with pytest.raises(ValueError, match="ncv must exceed"):
        prob.solve((0.0, 0.0), 2, extra=2, ncv=3)
    with pytest.raises(RuntimeError, match="SLEPc converged only"):
        BlochProblem(square(6), polarization="sh", lam_hat=LAM_HAT).solve(
            (1.0, 0.2), 6, tol=1e-15, max_it=1
        )
    with pytest.raises(ValueError, match="at least 2 points"):
        high_symmetry_path(("G",))
    with pytest.raises(ValueError, match="unknown high-symmetry point"):
        high_symmetry_path(("G", "K"))
    strip = BlochProblem(mesh, polarization="sh", lam_hat=LAM_HAT, periodic=("x",))
    with pytest.raises(ValueError, match="not periodic in y"):
        strip.solve((0.0, 1.0), 2)


def test_non_matching_mesh_is_rejected():
    mesh = square(4)
    x = mesh.geometry.x
    i = np.flatnonzero(np.isclose(x[:, 0], 0.5) & np.isclose(x[:, 1], 0.0))
    x[i, 1] += 0.05  # move one node of the right side: it loses its partner on the left
    with pytest.raises(ValueError, match="not periodic in x.*no partner"):
        BlochProblem(mesh, polarization="sh", lam_hat=LAM_HAT)
    # periodic in y only is still fine for this mesh
    BlochProblem(mesh, polarization="sh", lam_hat=LAM_HAT, periodic=("y",))
