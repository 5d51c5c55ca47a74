"""Device families: meshes and areas, power balance, symmetry, coupling, bad input."""

import dataclasses

import numpy as np
import pytest

from pncdolfinx.config import config_from_dict
from pncdolfinx.geometry.devices import FAMILIES, device_layout, reference_layout
from pncdolfinx.geometry.layouts import GeometryError
from pncdolfinx.params import (
    PML,
    Cavity,
    DeviceConfig,
    Hetero,
    Lattice,
    ParameterError,
    Ports,
    RaisingFilter,
    Resolution,
    TSplitter,
    Waveguide,
    omega_hat_from_W,
)

RESONANT = Lattice(inclusion="resonant", core_r_over_a=0.3, bridge_width=0.06)
RES = Resolution(h_bulk=0.15)
WG = Waveguide(n_rows=3, n_cols=9)
PORTS = Ports(sigma_length=2.0, gamma_out_x=2.5)
PML_SMALL = PML(left=3, right=3, bottom=1, top=1)


def small(device: str, **kw) -> DeviceConfig:
    """A small device of each family (a few 1e4 cells at h = 0.15 a)."""
    base = dict(waveguide=WG, cavity=Cavity(N=6, H=1), ports=PORTS, pml=PML_SMALL,
                resolution=RES)
    opts = {"drop_filter": None, "raising_filter": RaisingFilter(D=1),
            "raising_filter_2": RaisingFilter(D=1, cavities=2, spacing=2),
            "raising_filter_ends": RaisingFilter(D=1, ends=1),
            "hetero": Hetero(lattice=RESONANT, cavity=Cavity(N=6, H=1)),
            "t_splitter": TSplitter(junction=5, n_right=3, port_offset=1.5, cavity=True)}[device]
    if device == "t_splitter":
        base.update(ports=Ports(sigma_length=1.0), pml=PML(left=3, right=1, bottom=3, top=3))
    base.update(kw)
    opts = base.pop("options", opts)
    return DeviceConfig(device=device.removesuffix("_2").removesuffix("_ends"), options=opts,
                        **base)


CASES = ["drop_filter", "raising_filter", "raising_filter_2", "raising_filter_ends", "hetero",
         "t_splitter"]


def problem(cfg, pol, cache, layout=None):
    from mpi4py import MPI

    from pncdolfinx.spectrum import harmonic_problem

    return harmonic_problem(cfg, layout or device_layout(cfg), pol, comm=MPI.COMM_WORLD,
                            cache=cache)


def test_every_family_is_registered_with_its_table():
    assert {"drop_filter", "raising_filter", "hetero", "t_splitter"} <= set(FAMILIES)
    for name in ("raising_filter", "hetero", "t_splitter"):
        assert FAMILIES[name].table == name and FAMILIES[name].options is not None


@pytest.mark.parametrize("case", CASES)
def test_family_meshes_with_exact_group_areas(case, mesh_cache):
    from pncdolfinx.meshing import create_mesh

    cfg = small(case)
    for layout in (device_layout(cfg), reference_layout(cfg)):
        dm = create_mesh(layout, cfg.resolution, cache=mesh_cache)
        areas, exact = dm.areas(), layout.analytic_areas()
        assert set(areas) == set(exact)
        for name, a in exact.items():
            assert areas[name] == pytest.approx(a, rel=1e-6, abs=1e-9), name
        lengths = dm.lengths()
        for name, seg in layout.lines:
            assert lengths[name] == pytest.approx(seg.length, rel=1e-9), name


def test_reference_restores_every_design_cell():
    cfg = small("raising_filter_2")
    dev, ref = device_layout(cfg), reference_layout(cfg)
    assert len(dev.cavities) == 2 and ref.cavities == ()
    assert len(ref.holes()[0]) == len(dev.holes()[0]) + 2
    assert [p.name for p in ref.ports] == [p.name for p in dev.ports]


def test_resonant_inclusion_area_is_exact():
    from pncdolfinx.geometry.inclusions import ResonantHole

    inc = ResonantHole(0.45, 0.3, 0.06)
    # Monte Carlo-free check: integrate the indicator on a fine polar grid
    r = np.linspace(0.3, 0.45, 4001)[:-1] + 0.15 / 8000
    t = np.linspace(0, 2 * np.pi, 8001)[:-1] + np.pi / 8000
    R, T = np.meshgrid(r, t)
    x, y = R * np.cos(T), R * np.sin(T)
    vac = ~((np.abs(x) < 0.03) | (np.abs(y) < 0.03))
    numeric = (vac * R).sum() * (0.15 / 4000) * (2 * np.pi / 8000)
    assert inc.vacuum_area() == pytest.approx(numeric, rel=2e-4)


@pytest.mark.parametrize("pol, W", [("sh", 0.63),
                                    pytest.param("inplane", 0.5243017, marks=pytest.mark.slow)])
@pytest.mark.parametrize("case", CASES)
def test_power_balance(case, pol, W, mesh_cache):
    from pncdolfinx.spectrum import power_balance

    cfg = small(case)
    hp = problem(cfg, pol, mesh_cache)
    om = float(omega_hat_from_W(W))
    b = power_balance(hp, hp.solve(om), om)
    assert b.source > 0
    assert b.pml == pytest.approx(b.source, rel=1e-8)  # exact for the discrete solution
    assert b.error < 0.01  # source = outflow through the physical region's boundary
    assert abs(b.radiated) < 0.01 * b.source  # in the gap, power leaves by the guides only


def test_a_guide_that_ends_in_the_crystal_reflects_all_of_its_power(mesh_cache):
    """``ends``: past its end the guide is closed by the row of plug holes, so without its
    cavity the device sends the incident power (the straight guide's) back: net input, the
    lower guide's power and the radiation through the crystal all vanish.
    """
    from pncdolfinx.geometry.devices import normalization_layout
    from pncdolfinx.spectrum import power_balance

    cfg = small("raising_filter_ends")
    om = float(omega_hat_from_W(0.63))
    inc, port = normalization_layout(cfg)
    assert inc.name == "straight_waveguide" and port == "out"
    hp_inc = problem(cfg, "sh", mesh_cache, layout=inc)
    p_inc = hp_inc.line_flux(hp_inc.solve(om), om, "gamma_out")
    hp = problem(cfg, "sh", mesh_cache, layout=reference_layout(cfg))
    u = hp.solve(om)
    p_net = hp.line_flux(u, om, "gamma_in")
    p_drop = hp.line_flux(u, om, "gamma_drop")
    b = power_balance(hp, u, om)
    assert p_inc > 0
    assert abs(p_net) < 1e-3 * p_inc and abs(p_drop) < 1e-3 * p_inc
    assert abs(b.radiated) < 1e-3 * b.source  # no leak round the end through the crystal


def test_closed_guides_raise_all_of_the_power_where_open_ones_raise_a_quarter(mesh_cache):
    """One standing-wave mode between two guides, at its resonance: an open device sends
    1/4 of the power into the lower guide's right port (the mode decays into four guide
    directions alike), a closed one (``ends``: each guide stops past the cavity) all of it
    (two channels, equal by the device's inversion symmetry about the cavity). The two
    differ fourfold; the small device's coarse mesh and short PMLs leave a few percent.
    """
    from pncdolfinx.solvers.modes import complex_modes
    from pncdolfinx.spectrum import DeviceModel

    raised = {}
    for ends in (None, 1):
        cfg = small("raising_filter", cavity=Cavity(N=2, H=1, design=np.ones((2, 2))),
                    options=RaisingFilter(D=1, ends=ends),
                    pml=PML(left=8, right=8, bottom=1, top=1))
        model = DeviceModel(cfg, "sh", cache=mesh_cache)
        mode = max(complex_modes(model.device, 0.597, nev=4), key=lambda m: m.fraction)
        assert mode.fraction > 0.2 and 0.59 < mode.W.real < 0.60  # the solid cell's mode
        got = model.evaluate(mode.W.real)
        raised[ends] = got["phi_out"] / got["phi_out_ref"]
        model.free()
    assert raised[None] == pytest.approx(0.25, abs=0.03), raised
    assert raised[1] == pytest.approx(1.0, abs=0.05), raised


def test_raising_filter_without_cavities_keeps_the_power_in_its_guide(mesh_cache):
    cfg = small("raising_filter_2")
    hp = problem(cfg, "sh", mesh_cache, layout=reference_layout(cfg))
    om = float(omega_hat_from_W(0.63))
    u = hp.solve(om)
    p_in = hp.line_flux(u, om, "gamma_in")
    p_drop = hp.line_flux(u, om, "gamma_drop")
    p_back = -hp.line_flux(u, om, "gamma_back")
    assert p_in > 0
    assert abs(p_drop) < 1e-3 * p_in and abs(p_back) < 1e-3 * p_in


T_SPLIT_SCRIPT = """
import dataclasses, json, sys
sys.path.insert(0, "tests")
from mpi4py import MPI
from test_devices import problem, small
from pncdolfinx.params import omega_hat_from_W
out = {}
for cavity in (True, False):
    cfg = small("t_splitter")
    cfg = dataclasses.replace(cfg, options=dataclasses.replace(cfg.options, cavity=cavity))
    hp = problem(cfg, "sh", sys.argv[1])
    om = float(omega_hat_from_W(0.63))
    u = hp.solve(om)
    out[str(cavity)] = [hp.line_flux(u, om, "gamma_in"),
                        hp.line_flux(u, om, "gamma_up", (0.0, 1.0)),
                        hp.line_flux(u, om, "gamma_down", (0.0, -1.0))]
if MPI.COMM_WORLD.rank == 0:
    print(json.dumps(out))
"""


@pytest.mark.mpi
def test_t_splitter_splits_equally_on_one_and_two_ranks(tmp_path):
    """The device is meshed as two mirror halves, so up and down are images node for node."""
    from conftest import run_mpi

    for n in (1, 2):
        res = run_mpi(T_SPLIT_SCRIPT, n=n, args=(str(tmp_path),))
        for cavity, (_, up, down) in res.items():
            assert up > 0, cavity
            assert abs(up - down) < 1e-6 * up, (n, cavity, up, down)
        assert res["True"][1] > 0.1 * res["True"][0]  # the filled junction cell transmits


def test_t_splitter_with_an_asymmetric_cavity_is_meshed_whole():
    cfg = small("t_splitter")
    d = np.ones((6, 6), dtype=np.int8)
    d[0, 2:4] = 0  # a notch in the bottom row only: not mirror symmetric about y = 0
    assert device_layout(cfg).mirror_y == 0.0
    assert device_layout(dataclasses.replace(cfg, cavity=Cavity(N=6, H=1, design=d))
                         ).mirror_y is None


def test_mirror_meshing_refuses_an_asymmetric_layout():
    lay = device_layout(small("drop_filter"))  # the cavity sits above the guide only
    with pytest.raises(GeometryError, match="not mirror symmetric"):
        dataclasses.replace(lay, mirror_y=0.0)


def test_hetero_incidence_from_the_right_mirrors_the_ports():
    left = device_layout(small("hetero"))
    cfg = small("hetero")
    right = device_layout(dataclasses.replace(
        cfg, options=dataclasses.replace(cfg.options, incidence="right")))
    sl, sr = dict(left.lines)["source"], dict(right.lines)["source"]
    assert sr.x0 == pytest.approx(WG.n_cols - sl.x0)
    assert right.port("out").normal == (-1.0, 0.0)
    assert dict(right.monitors)["sigma_out"].x0 == 0.0


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("table, match", [
    ({"device": "t_splitter", "ports": {"gamma_in_x": 8.0}},
     r"Ports.gamma_in_x = 8.0 must lie on the input arm"),
    ({"device": "raising_filter", "ports": {"gamma_out_x": 30.0}},
     r"Gamma_in .* must lie left of Gamma_out"),
    ({"device": "raising_filter", "cavity": {"column": 40}}, r"Cavity.column"),
    ({"device": "raising_filter", "raising_filter": {"ends": 11}},
     r"RaisingFilter.ends = 11 carries a guide past the crystal's right end"),
    ({"device": "raising_filter", "raising_filter": {"ends": 1.5}}, r"RaisingFilter.ends"),
    ({"device": "raising_filter", "raising_filter": {"ends": 0, "plug_r_over_a": 0.45}},
     r"RaisingFilter.plug_r_over_a = 0.45 is too large for Waveguide.w = 0.7"),
    ({"device": "raising_filter", "raising_filter": {"plug_r_over_a": 0.5}},
     r"RaisingFilter.plug_r_over_a"),
    ({"device": "t_splitter", "t_splitter": {"cavity": True, "gap": 9}}, r"TSplitter.gap"),
    ({"device": "t_splitter", "t_splitter": {"junction": 2.5}}, r"TSplitter.junction"),
    ({"device": "t_splitter", "t_splitter": {"port_offset": 9}}, r"TSplitter.port_offset"),
    ({"device": "hetero", "hetero": {"split": 40}}, r"Hetero.split"),
    ({"device": "hetero", "hetero": {"cavity": {"column": 30}}}, r"Hetero.cavity.column"),
    ({"device": "hetero", "hetero": {"incidence": "up"}}, r"Hetero.incidence"),
    ({"device": "drop_filter", "raising_filter": {}}, r"\[raising_filter\] belongs to"),
    ({"device": "spiral"}, r"device = 'spiral' is not a device family"),
    ({"lattice": {"inclusion": "resonant", "core_r_over_a": 0.5}},
     r"Lattice.core_r_over_a"),
    ({"lattice": {"inclusion": "resonant", "core_r_over_a": 0.3, "bridge_width": 0.4}},
     r"Lattice.bridge_width"),
])
def test_bad_device_input_names_the_parameter(table, match):
    with pytest.raises(ParameterError, match=match):
        device_layout(config_from_dict(table))


def test_a_cavity_off_its_lattice_block_is_refused():
    cfg = small("raising_filter_2")
    with pytest.raises(GeometryError, match="RaisingFilter.offset: the cavity cell"):
        device_layout(dataclasses.replace(cfg, options=RaisingFilter(D=1, cavities=2,
                                                                     spacing=2, offset=9)))


def test_port_inside_a_pml_is_refused():
    with pytest.raises(GeometryError, match="Ports.source_x .* PML"):
        device_layout(small("raising_filter", ports=Ports(source_x=9.5, gamma_in_x=9.7)))


# ------------------------------------------------------------------ optimization on families
@pytest.mark.parametrize("case, goal", [("raising_filter", "raise"),
                                        ("raising_filter_ends", "raise"), ("hetero", "drop"),
                                        ("t_splitter", "drop")])
def test_condensed_equals_glued_solve_on_each_family(case, goal, mesh_cache):
    from pncdolfinx.optimize.condensed import CondensedEvaluator
    from pncdolfinx.optimize.filters import random_feasible_designs

    cfg = small(case, cavity=Cavity(N=6, H=1))
    ev = CondensedEvaluator(cfg, "sh", 0.63, cache=mesh_cache, goal=goal)
    assert ev.port.name == {"raising_filter": "drop", "raising_filter_ends": "drop",
                            "hetero": "out", "t_splitter": "up"}[case]
    for d in [*random_feasible_designs(6, 2, 5), np.ones((6, 6), dtype=np.int8)]:
        res = ev.evaluate(d)
        E, phi = ev.glued_solve(d)
        assert res.feasible
        assert res.E == pytest.approx(E, rel=1e-8)
        assert res.seconds["phi_out"] == pytest.approx(phi, rel=1e-8)
        expect = E / ev.E_ref if goal == "drop" else 1.0 - E / ev.E_ref
        assert res.fitness == pytest.approx(expect, rel=1e-8)


def test_two_cavity_raising_filter_has_no_single_design_cell(mesh_cache):
    from pncdolfinx.optimize.condensed import design_cell

    with pytest.raises(ParameterError, match="two cavities"):
        design_cell(small("raising_filter_2"))


def test_input_reflection_agrees_with_the_reflected_wave(mesh_cache):
    """R = 1 - Phi_in / Phi_in(ref) against |u - u_ref|^2 / |u_ref|^2 before the cavity.

    Between the source and the cavity, u - u_ref is the reflected wave alone; at the cell's
    mirror planes on the strip's centre line the forward and backward Bloch functions have
    equal magnitude, so the ratio is the power reflection, point by point.
    """
    from pncdolfinx.solvers.modes import complex_modes
    from pncdolfinx.solvers.sampling import sample
    from pncdolfinx.spectrum import DeviceModel

    cfg = small("drop_filter", waveguide=Waveguide(n_rows=5, n_cols=15),
                cavity=Cavity(N=2, H=1, design=np.ones((2, 2))), pml=PML_SMALL)
    model = DeviceModel(cfg, "sh", cache=mesh_cache)
    mode = complex_modes(model.device, 0.596, nev=2)[0]
    fwhm = mode.W.real / mode.Q
    x = np.concatenate([np.arange(2, 6), np.arange(2, 6) + 0.5])  # source x = 1, cavity 7
    pts = np.column_stack([x, 0 * x])
    Rs = []
    for W in (mode.W.real, mode.W.real + 0.7 * fwhm, mode.W.real - 3 * fwhm):
        p = model.evaluate(W)
        R = 1 - p["phi_in"] / p["phi_in_ref"]
        u = sample(model.last_field, pts)[0][:, 0]
        u_ref = sample(model.last_reference_field, pts)[0][:, 0]
        R_wave = np.abs(u - u_ref) ** 2 / np.abs(u_ref) ** 2
        # 3% : the two models are meshed apart (h = 0.15 a), which shifts T and R alike
        assert R == pytest.approx(np.mean(R_wave), abs=0.03), (W, R, R_wave)
        T = p["phi_out"] / p["phi_out_ref"]
        assert R + T == pytest.approx(1.0, abs=0.005)  # lossless: nothing leaves the gap
        Rs.append(R)
    assert Rs[0] > 0.95 and 0.2 < Rs[1] < 0.5 and Rs[2] < 0.1  # a Lorentzian drop


@pytest.mark.parametrize("name, size, sigma", [
    ("fig04_model_19x12.7", (19.0, 12.7), 3.0), ("fig04_model_23x16.7", (23.0, 16.7), 3.0),
    ("fig05_sigma_2a", (21.0, 14.7), 2.0), ("fig05_sigma_4a", (21.0, 14.7), 4.0)])
def test_paper_model_sizes_and_sigma_lengths(name, size, sigma):
    """The drop-filter variants of the paper's Figs. 4 and 5 describe what they say."""
    from pathlib import Path

    from pncdolfinx.config import load_config

    cfg = load_config(Path(__file__).parents[1] / "examples/paper" / f"{name}.toml")
    lay = device_layout(cfg)
    box = lay.interior
    assert (box.x1 - box.x0, box.y1 - box.y0) == pytest.approx(size)
    region = dict(lay.monitors)[lay.output_port.region]
    assert region.x1 - region.x0 == pytest.approx(sigma)
    assert region.x1 == pytest.approx(box.x1)  # Sigma_out ends at the crystal's right edge
    assert cfg.cavity.design.shape == (60, 60) and 0 < cfg.cavity.design.mean() < 1


def test_a_mode_of_the_second_cavity_counts_as_a_cavity_mode(mesh_cache):
    """The hetero-structure's right cavity (group ``cavity_2``) holds its mode's energy.

    The mode search ranks modes by their energy share in the cavities, and the spectrum
    seeds only modes with a share of at least 10%: counted over the first cavity alone,
    the right section's filter (Fig. 15: the Fig. 14a cavity) was invisible to it.
    """
    from pncdolfinx.spectrum import DeviceModel

    filled = Cavity(N=2, H=1, design=np.ones((2, 2)))
    cfg = dataclasses.replace(
        small("hetero", waveguide=Waveguide(n_rows=4, n_cols=14),
              cavity=Cavity(N=2, H=1, design=np.zeros((2, 2)))),  # no mode near 0.596
        options=Hetero(lattice=Lattice(), cavity=filled))  # the filled cell's mode
    model = DeviceModel(cfg, "sh", cache=mesh_cache)
    modes = model.modes(0.596, nev=3)
    best = max(modes, key=lambda m: m.fraction)
    assert abs(best.W.real - 0.596) < 0.01 and best.fraction > 0.3, \
        [(m.W.real, m.Q, m.fraction) for m in modes]
    dm = model.device.dm
    assert {"cavity", "cavity_2"} <= set(dm.cell_groups)
    from pncdolfinx.solvers.modes import complex_modes

    alone = complex_modes(model.device, 0.596, nev=3, region="cavity")  # the first alone
    same = min(alone, key=lambda m: abs(m.W - best.W))
    assert same.fraction < 0.01


def test_the_objective_does_not_depend_on_the_length_of_sigma_out(mesh_cache):
    """E, the mean <P_x> over Sigma_out, is the same over 2a, 2.5a and 3a of the guide.

    The strip is solid, so the power it carries changes along x only through its edges,
    where the guided mode's lateral flux is tiny: Fig. 5's GA runs with Sigma_out = 2a, 3a
    and 4a score every design alike (to 1e-5) and find the same cavity.
    """
    from mpi4py import MPI

    from pncdolfinx.spectrum import reference_problem

    E = {}
    om = float(omega_hat_from_W(0.6263))
    for length in (2.0, 2.5, 3.0):
        cfg = small("drop_filter", ports=Ports(sigma_length=length, gamma_out_x=2.5))
        hp = reference_problem(cfg, "sh", comm=MPI.COMM_WORLD, cache=mesh_cache)
        E[length] = hp.area_flux(hp.solve(om), om)
    assert E[3.0] > 0
    assert E[2.0] == pytest.approx(E[3.0], rel=1e-4)
    assert E[2.5] == pytest.approx(E[3.0], rel=1e-4)
