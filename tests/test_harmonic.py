"""Harmonic SH and plane-strain solves with PML: closed forms, power balance, reflection."""

import numpy as np
import pytest
from conftest import run_mpi

from pncdolfinx.analysis.reflection import fit_bloch_waves
from pncdolfinx.geometry.devices import device_layout
from pncdolfinx.geometry.layouts import drop_filter, homogeneous_strip
from pncdolfinx.meshing import create_mesh
from pncdolfinx.params import (
    PML,
    Cavity,
    DeviceConfig,
    Material,
    ParameterError,
    Ports,
    Resolution,
    Sweep,
    Waveguide,
    omega_hat_from_W,
)
from pncdolfinx.solvers.harmonic import HarmonicProblem
from pncdolfinx.solvers.sampling import sample

LAM = Material().lam_hat
ENDS = {"outer_left": "clamped", "outer_right": "clamped"}
# in-plane: rollers (u_y = 0) on the faces make the strip carry a pure P wave
ROLLERS = {**ENDS, "outer_bottom": "roller_y", "outer_top": "roller_y"}


@pytest.fixture(scope="module")
def strip(mesh_cache):
    return create_mesh(homogeneous_strip(8.0, 1.0, pml=4), Resolution(h_bulk=0.1),
                       cache=mesh_cache)


@pytest.mark.parametrize(("pol", "bc", "modulus"), [("sh", ENDS, 1.0),
                                                     ("inplane", ROLLERS, LAM + 2.0)])
@pytest.mark.parametrize("W", [0.3, 0.6])
def test_plane_wave_flux_closed_form(strip, pol, bc, modulus, W):
    """Flux of the launched wave = omega M k |A|^2 / 2 per unit width (M = mu or lam+2mu)."""
    hp = HarmonicProblem(strip, polarization=pol, lam_hat=LAM, pml=PML(alpha=3.0), boundary=bc)
    om = omega_hat_from_W(W)
    u = hp.solve(om)
    k = om / np.sqrt(modulus)  # c = sqrt(M / rho)
    pts = np.column_stack([np.linspace(3.5, 6.5, 7), np.full(7, 0.2)])
    fit = fit_bloch_waves(sample(u, pts)[0][:, 0])
    assert fit.reflection < 1e-4  # a travelling wave: the PML absorbs it
    assert fit.k == pytest.approx(k * 0.5, rel=1e-3)  # samples 0.5 apart: the right speed
    # closed form: a line force F per unit height launches |A| = F / (2 M k) each way,
    # carrying omega M k |A|^2 / 2 = F^2 / (8 c) per unit height (F = 1, height 1)
    exact = 1.0 / (8.0 * np.sqrt(modulus))
    assert abs(fit.A) == pytest.approx(1.0 / (2 * modulus * k), rel=0.005)
    assert om * modulus * k * abs(fit.A) ** 2 / 2 == pytest.approx(exact, rel=0.01)
    E = hp.area_flux(u, om, "sigma_out")
    assert E == pytest.approx(exact, rel=0.01)
    for line in ("gamma_in", "gamma_out"):
        assert hp.line_flux(u, om, line) == pytest.approx(E, rel=0.01)  # line = strip average


@pytest.mark.parametrize(("pol", "bc"), [("sh", ENDS), ("inplane", ROLLERS)])
def test_power_balance_and_sign(strip, pol, bc):
    hp = HarmonicProblem(strip, polarization=pol, lam_hat=LAM, pml=PML(alpha=3.0), boundary=bc)
    om = omega_hat_from_W(0.45)
    u = hp.solve(om)
    right = hp.line_flux(u, om, "gamma_out")
    left = hp.line_flux(u, om, "gamma_back")
    assert right > 0 and left < 0  # waves leave the source in both directions: +x positive
    src, absorbed = hp.source_power(u, om), hp.pml_absorption(u, om)
    assert src == pytest.approx(right - left, rel=0.01)
    assert absorbed == pytest.approx(right - left, rel=0.01)
    assert absorbed == pytest.approx(src, rel=1e-8)  # discrete identity of the forms


def test_operator_is_complex_symmetric_and_factor_reusable(strip):
    hp = HarmonicProblem(strip, polarization="inplane", lam_hat=LAM, boundary=ROLLERS)
    om = omega_hat_from_W(0.5)
    A = hp.operator(om)
    At = A.copy()
    At.transpose()
    At.axpy(-1.0, A)
    assert At.norm() < 1e-12 * A.norm()
    assert np.abs(A.getDiagonal().array.imag).max() > 0  # the PML really is complex
    assert hp.symmetric()
    u = hp.solve(om)  # L D L^T, since A^T = A
    assert hp._lu.ksp.getPC().getType() == "cholesky"
    lu = hp.factor(om)  # LU
    assert lu.ksp.getPC().getType() == "lu"
    x = u.x.petsc_vec.duplicate()
    lu.solve(hp.b, x)
    assert np.allclose(x.array, u.x.petsc_vec.array, rtol=1e-10, atol=1e-14)
    hp.free_factors()  # the next solve factors again
    assert np.allclose(hp.solve(om).x.array, u.x.array, rtol=1e-12, atol=1e-14)
    hp.free_operators()  # assembled again by the next solve
    assert hp._K is None and hp._M is None
    assert np.allclose(hp.solve(om).x.array, u.x.array, rtol=1e-12, atol=1e-14)


def test_an_operator_that_is_not_symmetric_is_factored_as_lu(strip):
    hp = HarmonicProblem(strip, polarization="sh", lam_hat=LAM, boundary=ENDS)
    assert hp.symmetric()
    K = hp.K
    K.setValue(0, 1, 1e-3 * K.norm(), addv=True)  # one entry without its mirror
    K.assemble()
    hp._symmetric = None
    assert not hp.symmetric()
    hp.solve(omega_hat_from_W(0.5))
    assert hp._lu.ksp.getPC().getType() == "lu"


def test_bad_input(strip):
    hp = HarmonicProblem(strip, polarization="sh", lam_hat=LAM, boundary=ENDS)
    for om in (0.0, -1.0, float("inf"), float("nan")):
        with pytest.raises(ParameterError, match=r"must lie in \(0, inf\)"):
            hp.solve(om)
    with pytest.raises(ParameterError, match="empty"):
        Sweep(W_min=0.6, W_max=0.6)
    with pytest.raises(ParameterError, match="polarization"):
        HarmonicProblem(strip, polarization="p", lam_hat=LAM)
    with pytest.raises(ParameterError, match="roller_y on 'outer_top' needs the in-plane"):
        HarmonicProblem(strip, polarization="sh", lam_hat=LAM, boundary={"outer_top": "roller_y"})
    dm = create_mesh(homogeneous_strip(8.0, 1.0, pml=0.5), Resolution(h_bulk=1.0))
    with pytest.raises(ParameterError, match="PML.left = 0.5 a is thinner than one element"):
        HarmonicProblem(dm, polarization="sh", lam_hat=LAM)


def test_source_outside_the_strip_is_refused():
    wg = Waveguide(n_cols=9, n_rows=3)
    cfg = DeviceConfig(waveguide=wg, ports=Ports(source_x=12.0, gamma_in_x=13.0))
    with pytest.raises(ParameterError, match=r"Ports.source_x = 12.0 puts the line outside "
                                             r"the strip of the crystal \(0 < x < 9\)"):
        device_layout(cfg)
    cfg = DeviceConfig(waveguide=wg, ports=Ports(source_x=0.5, gamma_in_x=5.0, gamma_out_x=5.0))
    with pytest.raises(ParameterError, match="Gamma_in .* must lie left of Gamma_out"):
        device_layout(cfg)


def straight_guide(n_cols=14, n_rows=3):
    return DeviceConfig(waveguide=Waveguide(n_cols=n_cols, n_rows=n_rows),
                        pml=PML(left=10, right=10, bottom=2, top=2))


PAPER_W = {"sh": (0.382547, 0.6263142, 0.7126512), "inplane": (0.394831, 0.5243017, 0.6102969)}


@pytest.mark.slow
@pytest.mark.parametrize("pol", ["sh", "inplane"])
def test_pml_reflection_of_the_straight_pnc_guide(pol, mesh_cache):
    from pncdolfinx.spectrum import check_pml

    res = check_pml(straight_guide(), pol, PAPER_W[pol], cache=mesh_cache)
    assert max(res.reflection) < 0.01, res.reflection
    assert all(abs(r - 1.0) < 0.01 for r in res.ratio), res.ratio  # lossless guide: T = 1


@pytest.mark.slow
def test_straight_guide_transmits_across_the_gap(mesh_cache):
    from pncdolfinx.spectrum import DeviceModel

    cfg = straight_guide(n_cols=12)
    model = DeviceModel(cfg, "sh", cache=mesh_cache, reference=False)
    # a device without cavity: Gamma_in and Gamma_out see the same guided wave
    model.mesh = create_mesh(drop_filter(cfg, with_cavity=False), cfg.resolution,
                             cache=mesh_cache)
    model.device = HarmonicProblem(model.mesh, polarization="sh", lam_hat=LAM, pml=cfg.pml)
    for W in np.linspace(0.60, 0.66, 4):
        p = model.evaluate(W)
        assert p["phi_out"] / p["phi_in"] == pytest.approx(1.0, abs=0.01), W


def small_filter(h=0.15, n_lig=2):
    return DeviceConfig(waveguide=Waveguide(n_cols=9, n_rows=3),
                        cavity=Cavity(N=2, H=1, design=np.ones((2, 2))),
                        pml=PML(left=6, right=6, bottom=1, top=1),
                        resolution=Resolution(h_bulk=h, ligament_elements=n_lig))


@pytest.mark.slow
def test_cavity_dip_and_convergence_of_T(mesh_cache):
    from pncdolfinx.spectrum import DeviceModel

    # the filled cell next to the guide (H = 1) has an SH defect mode near W = 0.596
    W = np.linspace(0.590, 0.600, 11)
    model = DeviceModel(small_filter(), "sh", cache=mesh_cache)
    T = np.array([(p := model.evaluate(w))["phi_out"] / p["phi_out_ref"] for w in W])
    assert T.min() < 0.6 and T.max() > 0.9  # a dip
    w0 = W[np.argmin(T)]
    Ts = []
    for h, n in ((0.15, 2), (0.1, 3), (0.07, 4)):
        m = DeviceModel(small_filter(h, n), "sh", cache=mesh_cache)
        p = m.evaluate(w0 + 0.002)  # on the flank, where T is sensitive
        Ts.append(p["phi_out"] / p["phi_out_ref"])
    assert abs(Ts[2] - Ts[1]) < abs(Ts[1] - Ts[0]), Ts
    assert abs(Ts[2] - Ts[1]) < 0.02, Ts


MPI_SCRIPT = """
import json, sys
import numpy as np
from mpi4py import MPI
sys.path.insert(0, "tests")
from test_harmonic import small_filter
from pncdolfinx.spectrum import DeviceModel
cfg = small_filter(h=0.25)
m = DeviceModel(cfg, "inplane" if sys.argv[2] == "inplane" else "sh", cache=sys.argv[1])
p = m.evaluate(0.5958)
if MPI.COMM_WORLD.rank == 0:
    print(json.dumps(p))
"""


@pytest.mark.mpi
@pytest.mark.parametrize("pol", ["sh", "inplane"])
def test_same_T_on_two_ranks(tmp_path, pol):
    one = run_mpi(MPI_SCRIPT, n=1, args=(str(tmp_path), pol))
    two = run_mpi(MPI_SCRIPT, n=2, args=(str(tmp_path), pol))
    T1 = one["phi_out"] / one["phi_out_ref"]
    T2 = two["phi_out"] / two["phi_out_ref"]
    assert T2 == pytest.approx(T1, rel=1e-8)
    for key in ("phi_in", "phi_out", "E"):
        assert two[key] == pytest.approx(one[key], rel=1e-8), key
