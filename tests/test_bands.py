"""Band structure workflow: calibrated gaps, convergence, guided modes and their parity."""

import json

import numpy as np
import pytest
from conftest import run_mpi

from pncdolfinx.bands import compute_bands, mirror_parity
from pncdolfinx.cli import main
from pncdolfinx.params import Bands, DeviceConfig, Lattice, ParameterError, Resolution, Waveguide

PAPER = {"sh": (0.346, 0.781, 0.772), "inplane": (0.392, 0.616, 0.444)}


def widest(cell):
    return max(cell.gaps, key=lambda g: g.relative)


def test_calibrated_default_reproduces_paper_gaps(mesh_cache):
    study = Bands(n_per_segment=10, n_bands=6, supercell=False)
    result = compute_bands(DeviceConfig(), study, cache=mesh_cache)
    for pol, (lo, hi, rel) in PAPER.items():
        g = widest(result.unit_cell[pol])
        assert g.lower == pytest.approx(lo, rel=0.01), pol
        assert g.upper == pytest.approx(hi, rel=0.01), pol
        assert g.relative == pytest.approx(rel, rel=0.01), pol
    # the first SH gap lies between bands 1 and 2; the in-plane one between bands 3 and 4
    assert widest(result.unit_cell["sh"]).band == 0
    assert widest(result.unit_cell["inplane"]).band == 2


def test_interior_samples_do_not_enter_the_gaps(mesh_cache):
    study = Bands(polarizations=("sh",), n_per_segment=6, n_bands=4, n_interior=8,
                  supercell=False)
    cell = compute_bands(DeviceConfig(), study, cache=mesh_cache).unit_cell["sh"]
    assert cell.interior["samples"] == 8
    assert cell.interior["edges_on_path"], cell.interior


@pytest.mark.slow
def test_gap_edges_converge_under_refinement(mesh_cache):
    study = Bands(n_per_segment=6, n_bands=6, supercell=False)
    edges = []
    # ligaments are 0.05 a wide: the asymptotic rate starts at about 2 elements across
    for h, n in ((0.05, 2), (0.025, 4), (0.0125, 8)):
        cfg = DeviceConfig(resolution=Resolution(h_bulk=h, ligament_elements=n))
        res = compute_bands(cfg, study, cache=mesh_cache)
        edges.append([e for p in ("sh", "inplane") for e in
                      (widest(res.unit_cell[p]).lower, widest(res.unit_cell[p]).upper)])
    e = np.array(edges)
    d1 = np.abs(e[1] - e[0]).max()
    d2 = np.abs(e[2] - e[1]).max()
    assert d2 < d1 / 4, (d1, d2)  # P2 on curved P2 geometry: measured ratio about 9
    assert d2 < 1e-4


@pytest.fixture(scope="module")
def sh_waveguide(mesh_cache):
    cfg = DeviceConfig(resolution=Resolution(h_bulk=0.1))
    study = Bands(polarizations=("sh",), n_per_segment=6, n_bands=4, n_kx=11, n_ky=5,
                  n_modes=10)
    return compute_bands(cfg, study, cache=mesh_cache).waveguide["sh"]


@pytest.mark.slow
def test_sh_waveguide_has_three_guided_modes_through_the_targets(sh_waveguide):
    d = sh_waveguide
    assert d.guided_count().max() == 3  # as the paper states
    # guided modes are either symmetric or antisymmetric about the strip, and both occur
    par = d.parity[d.guided]
    assert np.all(np.abs(par) > 0.98), par
    assert (par > 0).any() and (par < 0).any()
    # each SH target frequency of the paper lies on a guided branch
    for w in Bands().targets_sh:
        assert d.crossings(w), w
    assert not d.crossings(0.8)  # above the gap: no guided branch


def test_bad_band_input():
    with pytest.raises(ParameterError, match="Bands.path .*at least 2"):
        Bands(path=("G",))
    with pytest.raises(ParameterError, match="Bands.n_bands = -3"):
        Bands(n_bands=-3)
    with pytest.raises(ParameterError, match="Bands.polarizations"):
        Bands(polarizations=("te",))
    with pytest.raises(ParameterError, match="solid fall apart"):
        Lattice(r_over_a=0.5)


def test_pnc_bands_writes_json_and_png(tmp_path, mesh_cache):
    cfg = tmp_path / "b.toml"
    cfg.write_text("[resolution]\nh_bulk = 0.15\n[bands]\npolarizations = ['sh']\n"
                   "n_per_segment = 4\nn_bands = 4\nsupercell = false\n")
    assert main(["bands", str(cfg), "-o", str(tmp_path / "o"), "--cache", str(mesh_cache)]) == 0
    data = json.loads((tmp_path / "o/bands.json").read_text())
    sh = data["unit_cell"]["sh"]
    assert len(sh["k"]) == 13 and np.array(sh["W"]).shape == (13, 4)
    assert set(sh["gaps"][0]) >= {"lower", "upper", "relative"}
    assert data["W_definition"] == "fa/ct"
    assert (tmp_path / "o/bands.png").stat().st_size > 20_000


MPI_SCRIPT = """
import json, sys
import numpy as np
from mpi4py import MPI
from pncdolfinx import _stack
from pncdolfinx.bands import _sample_grid, mirror_parity
from pncdolfinx.geometry.layouts import waveguide_supercell
from pncdolfinx.meshing import create_mesh
from pncdolfinx.params import Lattice, Material, Resolution, Waveguide
from pncdolfinx.solvers.bloch import BlochProblem
lay = waveguide_supercell(Lattice(), Waveguide(n_rows=2))
dm = create_mesh(lay, Resolution(h_bulk=0.15), cache=sys.argv[1])
p = BlochProblem(dm.mesh, polarization="sh", lam_hat=Material().lam_hat, degree=2)
om, vecs = p.solve((0.6 * np.pi, 0.0), 6, return_vectors=True)
par = [mirror_parity(v, _sample_grid(lay, 12), "sh") for v in vecs]
if MPI.COMM_WORLD.rank == 0:
    print(json.dumps({"omega": om.tolist(), "parity": par}))
"""


@pytest.mark.mpi
def test_supercell_modes_and_parity_on_two_ranks(tmp_path):
    one = run_mpi(MPI_SCRIPT, n=1, args=(str(tmp_path),))
    two = run_mpi(MPI_SCRIPT, n=2, args=(str(tmp_path),))
    assert np.allclose(one["omega"], two["omega"], rtol=1e-8)
    assert np.allclose(np.abs(one["parity"]), np.abs(two["parity"]), atol=1e-6)
    assert np.all(np.abs(one["parity"]) > 0.98)  # every mode is even or odd about y = 0


def test_mirror_parity_of_known_fields(mesh_cache):
    import dolfinx

    from pncdolfinx.geometry.layouts import waveguide_supercell
    from pncdolfinx.meshing import create_mesh

    lay = waveguide_supercell(Lattice(), Waveguide(n_rows=2))
    dm = create_mesh(lay, Resolution(h_bulk=0.2), cache=mesh_cache)
    pts = np.array([(x, y) for x in np.linspace(-0.45, 0.45, 7)
                    for y in np.linspace(-2.5, 2.5, 41)])
    V = dolfinx.fem.functionspace(dm.mesh, ("Lagrange", 2))
    u = dolfinx.fem.Function(V)
    u.interpolate(lambda x: np.cos(2 * x[1]) + 1j * x[0])
    assert mirror_parity(u, pts, "sh") == pytest.approx(1.0, abs=1e-6)
    u.interpolate(lambda x: np.sin(2 * x[1]) * (1 + x[0] ** 2))
    assert mirror_parity(u, pts, "sh") == pytest.approx(-1.0, abs=1e-6)
    W = dolfinx.fem.functionspace(dm.mesh, ("Lagrange", 2, (2,)))
    v = dolfinx.fem.Function(W)
    v.interpolate(lambda x: np.vstack([np.cos(x[1]), np.sin(x[1])]))  # symmetric P-SV field
    assert mirror_parity(v, pts, "inplane") == pytest.approx(1.0, abs=1e-6)
    v.interpolate(lambda x: np.vstack([np.sin(x[1]), np.cos(x[1])]))
    assert mirror_parity(v, pts, "inplane") == pytest.approx(-1.0, abs=1e-6)
