"""Conforming gmsh meshes: group areas against the analytic values, lines, tags, errors."""

import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import run_mpi

from pncdolfinx.geometry import design as dz
from pncdolfinx.geometry import layouts
from pncdolfinx.geometry.devices import device_layout
from pncdolfinx.meshing import MeshingError, create_mesh
from pncdolfinx.params import PML, Cavity, DeviceConfig, Lattice, Ports, Resolution, Waveguide

AREA_RTOL = 1e-6


def small_config(design=None, N=6, H=1, r=0.45):
    return DeviceConfig(
        lattice=Lattice(r_over_a=r),
        waveguide=Waveguide(n_rows=3, n_cols=7),
        cavity=Cavity(N=N, H=H, design=design),
        ports=Ports(sigma_length=2.0, gamma_out_x=2.5),
        pml=PML(left=1, right=1, bottom=1, top=1),
        resolution=Resolution(h_bulk=0.2),
    )


def check_areas(dm):
    areas, exact = dm.areas(), dm.layout.analytic_areas()
    assert set(areas) == set(exact)
    for name in exact:
        assert areas[name] == pytest.approx(exact[name], rel=AREA_RTOL), name
    lengths = dm.lengths()
    for name, length in dm.layout.line_lengths().items():
        assert lengths[name] == pytest.approx(length, rel=1e-12), name


@pytest.fixture(scope="module")
def default_mesh(mesh_cache):
    return create_mesh(layouts.drop_filter(), Resolution(), cache=mesh_cache)


def test_default_device_areas(default_mesh):
    lay = default_mesh.layout
    assert lay.interior.x1 - lay.interior.x0 == 21
    assert lay.interior.y1 - lay.interior.y0 == pytest.approx(14.7)
    check_areas(default_mesh)
    s = default_mesh.summary()
    assert s["min_quality_sicn"] > 0.3
    assert s["min_scaled_jacobian"] > 0.5
    # the box area is the sum of all groups plus the holes
    _, radii = lay.holes()
    total = sum(s["areas"].values()) + np.pi * (radii**2).sum()
    assert total == pytest.approx(lay.box.area, rel=AREA_RTOL)


def test_default_device_monitors(default_mesh):
    lengths = default_mesh.lengths()
    for name in ("source", "gamma_in", "gamma_out"):
        assert lengths[name] == pytest.approx(0.7, rel=1e-12)
    assert default_mesh.areas()["sigma_out"] == pytest.approx(3 * 0.7, rel=1e-12)


@pytest.mark.parametrize("kind", ["random", "checkerboard", "checkerboard0", "solid", "vacuum",
                                  "corners", "border"])
def test_pixel_designs_mesh(kind, mesh_cache):
    N = 8
    if kind == "random":
        rng = np.random.default_rng(7)
        d = dz.check_connected(dz.decode(rng.integers(0, 2, dz.gene_count(N)), N), repair=True)
    elif kind == "checkerboard":
        d = dz.checkerboard(N)
    elif kind == "checkerboard0":
        d = dz.checkerboard(N, corner=0)
    elif kind == "solid":
        d = np.ones((N, N))
    elif kind == "vacuum":
        d = np.zeros((N, N))
    elif kind == "corners":  # solid blocks joined only at corners along the diagonals
        d = np.zeros((N, N))
        for k in range(N):
            d[k, k] = d[k, N - 1 - k] = 1
    else:  # vacuum ring on the cavity boundary around a solid core attached by bars
        d = np.ones((N, N))
        d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 0
        d[0, 3:5] = d[-1, 3:5] = d[3:5, 0] = d[3:5, -1] = 1
    dm = create_mesh(device_layout(small_config(d, N=N)), Resolution(h_bulk=0.2), cache=mesh_cache)
    check_areas(dm)
    assert dm.areas()["cavity"] == pytest.approx(np.sum(d) / N**2, rel=1e-12)
    n_pixel_facets = dm.mesh.comm.allreduce(len(dm.facets("pixels")))
    n_interface = dm.mesh.comm.allreduce(len(dm.facets("cavity_boundary")))
    if kind == "solid":
        assert n_pixel_facets == 0 and n_interface > 0
    elif kind == "vacuum":
        assert n_interface == 0 and n_pixel_facets > 0
    else:
        assert n_pixel_facets > 0


def test_pixel_boundary_length(mesh_cache):
    # one vacuum pixel in the middle of the cavity: its free boundary is 4 pixel edges
    N = 6
    d = np.ones((N, N))
    d[2:4, 2:4] = 0
    dm = create_mesh(device_layout(small_config(d, N=N)), Resolution(h_bulk=0.2), cache=mesh_cache)
    assert dm.lengths()["pixels"] == pytest.approx(4 * 2 / N, rel=1e-12)
    assert dm.lengths()["cavity_boundary"] == pytest.approx(4.0, rel=1e-12)


def test_disconnected_design_is_refused_or_repaired(mesh_cache):
    d = np.zeros((6, 6))
    d[2:4, 2:4] = 1
    with pytest.raises(dz.DesignError, match="not connected to the surrounding lattice"):
        device_layout(small_config(d))
    lay = layouts.drop_filter(small_config(d), repair=True)
    assert lay.cavities[0].design.sum() == 0


def test_unit_cell_is_periodic(mesh_cache):
    dm = create_mesh(layouts.unit_cell(Lattice(r_over_a=0.4)), Resolution(h_bulk=0.1),
                     cache=mesh_cache)
    check_areas(dm)
    x = dm.mesh.geometry.x
    for axis in (0, 1):
        lo = np.sort(x[np.isclose(x[:, axis], -0.5)][:, 1 - axis])
        hi = np.sort(x[np.isclose(x[:, axis], 0.5)][:, 1 - axis])
        assert len(lo) > 4
        assert np.allclose(lo, hi, atol=1e-12)


def test_supercell_areas(mesh_cache):
    lay = layouts.waveguide_supercell(Lattice(), Waveguide(n_rows=3))
    dm = create_mesh(lay, Resolution(h_bulk=0.15), cache=mesh_cache)
    check_areas(dm)
    x = dm.mesh.geometry.x
    lo = np.sort(x[np.isclose(x[:, 0], -0.5)][:, 1])
    hi = np.sort(x[np.isclose(x[:, 0], 0.5)][:, 1])
    assert np.allclose(lo, hi, atol=1e-12)
    y0, y1 = lay.box.y0, lay.box.y1  # periodic in y too (an array of far-apart guides)
    lo = np.sort(x[np.isclose(x[:, 1], y0)][:, 0])
    hi = np.sort(x[np.isclose(x[:, 1], y1)][:, 0])
    assert len(lo) > 2 and np.allclose(lo, hi, atol=1e-12)


def test_cache_is_used(mesh_cache):
    lay = device_layout(small_config())
    a = create_mesh(lay, Resolution(h_bulk=0.25), cache=mesh_cache)
    b = create_mesh(lay, Resolution(h_bulk=0.25), cache=mesh_cache)
    assert b.info["cached"] and a.path == b.path
    c = create_mesh(lay, Resolution(h_bulk=0.25, degree=3), cache=mesh_cache)
    assert c.path == a.path  # the FE degree does not change the mesh
    d = create_mesh(lay, Resolution(h_bulk=0.3), cache=mesh_cache)
    assert d.path != a.path


def test_impossible_geometry():
    with pytest.raises(layouts.GeometryError, match="outside the crystal region"):
        layouts.Layout("bad", layouts.Rect(0, 0, 3, 3), layouts.Rect(1, 1, 2, 2), (),
                       monitors=(("m", layouts.Rect(0, 0, 1.5, 1.5)),))
    with pytest.raises(layouts.GeometryError, match="crosses a hole"):
        layouts.Layout("bad", layouts.Rect(0, 0, 2, 2), layouts.Rect(0, 0, 2, 2),
                       (layouts.Block(0, 0, 2, 2, 0.4),),
                       lines=(("l", layouts.Segment(0.5, 0.1, 0.5, 1.9)),))


def test_gmsh_failure_is_a_clear_error(mesh_cache, monkeypatch):
    from pncdolfinx import meshing

    def broken(*args, **kwargs):
        raise Exception("OpenCASCADE exploded")

    monkeypatch.setattr(meshing, "build_model", broken)
    with pytest.raises(MeshingError, match="drop_filter: gmsh failed to mesh the layout: "
                                           "OpenCASCADE exploded"):
        create_mesh(device_layout(small_config()), Resolution(h_bulk=0.33), cache=mesh_cache)


MPI_SCRIPT = """
import json, sys
from mpi4py import MPI
sys.path.insert(0, "tests")
from test_meshing import small_config
import numpy as np
from pncdolfinx.geometry import design as dz
from pncdolfinx.geometry.devices import device_layout
from pncdolfinx.meshing import create_mesh
from pncdolfinx.params import Resolution
d = dz.decode(np.random.default_rng(3).integers(0, 2, dz.gene_count(8)), 8)
dm = create_mesh(device_layout(small_config(dz.check_connected(d, repair=True), N=8)),
                 Resolution(h_bulk=0.2), cache=sys.argv[1])
out = {"areas": dm.areas(), "lengths": dm.lengths(),
       "cells": dm.mesh.topology.index_map(2).size_global, "size": MPI.COMM_WORLD.size,
       "local": dm.mesh.topology.index_map(2).size_local}
local = MPI.COMM_WORLD.gather(out["local"])
if MPI.COMM_WORLD.rank == 0:
    out["locals"] = local
    print(json.dumps(out))
"""


@pytest.mark.mpi
def test_same_areas_on_two_ranks(mesh_cache, tmp_path):
    serial = run_mpi(MPI_SCRIPT, n=1, args=(str(tmp_path),))
    parallel = run_mpi(MPI_SCRIPT, n=2, args=(str(tmp_path),))
    assert parallel["size"] == 2 and min(parallel["locals"]) > 0  # really distributed
    assert parallel["cells"] == serial["cells"]
    for name, a in serial["areas"].items():
        assert parallel["areas"][name] == pytest.approx(a, rel=1e-12), name
    for name, a in serial["lengths"].items():
        assert parallel["lengths"][name] == pytest.approx(a, rel=1e-12, abs=1e-14), name
    json.dumps(parallel)


def test_a_field_of_another_degree_than_its_mesh_is_saved(mesh_cache, tmp_path):
    """`pnc spectrum` with `degree = 3` on the quadratic mesh wrote its field with XDMF,
    which takes only the mesh's own degree: the field is written as its P2 interpolant
    (exact at its nodes), the NPZ grid and the pictures from u itself.
    """
    import dolfinx.fem
    from mpi4py import MPI

    from pncdolfinx.resonance import _on_geometry_degree, save_field

    dm = create_mesh(layouts.unit_cell(Lattice()), Resolution(h_bulk=0.25, degree=3),
                     cache=mesh_cache)
    V = dolfinx.fem.functionspace(dm.mesh, ("Lagrange", 3))
    u = dolfinx.fem.Function(V, name="u")
    u.interpolate(lambda x: 1 + x[0] - 2 * x[1] + 1j * x[1])  # exact on curved cells too
    w = _on_geometry_degree(u)
    assert w.function_space.ufl_element().embedded_superdegree == 2
    xg = w.function_space.tabulate_dof_coordinates()
    assert np.allclose(w.x.array, 1 + xg[:, 0] - 2 * xg[:, 1] + 1j * xg[:, 1], atol=1e-12)
    save_field(u, dm.layout, tmp_path, "field", comm=MPI.COMM_WORLD)
    assert (tmp_path / "field.xdmf").exists() and (tmp_path / "field.npz").exists()


# a cavity with the square's symmetry, and vacuum on the mirror line x = 3.5
SYMMETRIC = np.ones((6, 6), dtype=np.int8)
SYMMETRIC[2:4, 2:4] = 0
SYMMETRIC[0, 0] = SYMMETRIC[0, 5] = SYMMETRIC[5, 0] = SYMMETRIC[5, 5] = 0


def test_mirror_meshing_is_symmetric_node_for_node(mesh_cache):
    """[resolution] mirror: the drop filter meshed as two halves about the vertical line
    through its cavity. gamma_in and gamma_out (x = 3, 4.5) are not each other's images
    about x = 3.5, nor are the source and Sigma_out: each group keeps its exact length and
    area, and every node's mirror image is a node."""
    from scipy.spatial import cKDTree

    from pncdolfinx.meshing import mesh_key, mirror_line_x

    cfg = small_config(design=SYMMETRIC)
    res = Resolution(h_bulk=0.2, mirror=True)
    lay = device_layout(cfg)
    assert mirror_line_x(lay, res) == pytest.approx(3.5)
    dm = create_mesh(lay, res, cache=mesh_cache)
    check_areas(dm)
    x = dm.mesh.geometry.x[:, :2]
    image = np.column_stack([7.0 - x[:, 0], x[:, 1]])
    dist, _ = cKDTree(x).query(image)
    assert dist.max() < 1e-12
    whole = create_mesh(lay, Resolution(h_bulk=0.2), cache=mesh_cache)
    check_areas(whole)
    dist, _ = cKDTree(whole.mesh.geometry.x[:, :2]).query(
        np.column_stack([7.0 - whole.mesh.geometry.x[:, 0], whole.mesh.geometry.x[:, 1]]))
    assert dist.max() > 1e-3  # (gmsh alone does not make it symmetric)
    # the half's cut along x = 3.5 (through solid pixels and between the holes above and
    # below the cavity) is inside the device: not a pixel or hole boundary
    a, b = dm.lengths(), whole.lengths()
    assert a["pixels"] == pytest.approx(b["pixels"], rel=1e-12)
    assert a["holes"] == pytest.approx(b["holes"], rel=1e-5)
    assert mesh_key(lay, res) != mesh_key(lay, Resolution(h_bulk=0.2))
    # what has no cavity to mirror about (the reference device) is meshed whole
    assert mirror_line_x(lay.reference(), res) is None


def test_mirror_meshing_refuses_a_device_without_that_mirror():
    from pncdolfinx.meshing import mesh_key

    res = Resolution(h_bulk=0.2, mirror=True)
    lopsided = replace(small_config(design=SYMMETRIC), pml=PML(left=1, right=2, bottom=1, top=1))
    with pytest.raises(MeshingError, match="its own mirror image about the vertical line"):
        mesh_key(device_layout(lopsided), res)
    with pytest.raises(MeshingError, match="its own mirror image about the vertical line"):
        create_mesh(device_layout(lopsided), res)
    from test_devices import small

    with pytest.raises(MeshingError, match="horizontal mirror y = 0"):
        mesh_key(device_layout(small("t_splitter")), res)
    # the condensed evaluator's exterior is mirrored too, its cell's sides split at their
    # middle: an odd number of fixed boundary segments has no node there
    exterior = replace(device_layout(small_config(design=SYMMETRIC)), boundary_segments=6)
    assert mesh_key(exterior, res) != mesh_key(exterior, Resolution(h_bulk=0.2))
    with pytest.raises(MeshingError, match="its 5 boundary segments a side must be an even"):
        mesh_key(replace(exterior, boundary_segments=5), res)
    from pncdolfinx.params import ParameterError

    with pytest.raises(ParameterError, match="mirror.*must be true or false"):
        Resolution(mirror="yes")
