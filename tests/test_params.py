"""Parameter validation, TOML loading and the frequency unit."""

import math

import numpy as np
import pytest

from pncdolfinx.config import ConfigError, load_config, parse_design
from pncdolfinx.geometry.devices import device_layout
from pncdolfinx.geometry.layouts import GeometryError
from pncdolfinx.params import (
    PML,
    Cavity,
    DeviceConfig,
    Lattice,
    Material,
    ParameterError,
    Ports,
    Resolution,
    W_from_omega_hat,
    Waveguide,
    omega_hat_from_W,
)


def write(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_silicon_defaults():
    m = Material()
    assert m.c_t == pytest.approx(math.sqrt(72.835e9 / 2330.0))
    assert m.c_l / m.c_t == pytest.approx(math.sqrt(85.502 / 72.835 + 2.0))
    assert m.speed_ratio == pytest.approx(m.c_l / m.c_t)


@pytest.mark.parametrize("r", [-0.1, 0.0, 0.5, 0.6, float("nan")])
def test_radius_out_of_range(r):
    with pytest.raises(ParameterError, match=r"Lattice.r_over_a .*0 < r/a < 0.5"):
        Lattice(r_over_a=r)


def test_material_errors():
    with pytest.raises(ParameterError, match="Material.rho"):
        Material(rho=-1.0)
    with pytest.raises(ParameterError, match="Material.lam .*bulk modulus"):
        Material(lam=-1e12)


@pytest.mark.parametrize("N", [3, 7, 0, 1])
def test_odd_N(N):
    with pytest.raises(ParameterError, match=r"Cavity.N = .* even integer"):
        Cavity(N=N)


def test_negative_strip():
    with pytest.raises(ParameterError, match=r"Waveguide.w = -0.1 .*>= 0"):
        Waveguide(w=-0.1)


def test_H_too_large_for_rows():
    cfg = DeviceConfig(waveguide=Waveguide(n_rows=3), cavity=Cavity(H=3))
    with pytest.raises(GeometryError, match=r"Cavity.H = 3 rows is too large .*n_rows = 3"):
        device_layout(cfg)


def test_pml_must_be_whole_cells():
    with pytest.raises(ParameterError, match="PML.left = 2.5 .*whole number of lattice cells"):
        PML(left=2.5)


def test_ports_order():
    with pytest.raises(ParameterError, match="Gamma_in must lie downstream"):
        Ports(source_x=3.0, gamma_in_x=2.0)
    cfg = DeviceConfig(waveguide=Waveguide(n_cols=5), ports=Ports(gamma_in_x=3, gamma_out_x=3))
    with pytest.raises(GeometryError, match="Gamma_in .* left of Gamma_out"):
        device_layout(cfg)


def test_design_shape_checked():
    with pytest.raises(ParameterError, match="N x N = 4 x 4"):
        Cavity(N=4, design=np.ones((6, 6)))
    with pytest.raises(ParameterError, match="0 .vacuum. or 1"):
        Cavity(N=2, design=np.full((2, 2), 2))


def test_resolution_errors():
    with pytest.raises(ParameterError, match="Resolution.h_bulk"):
        Resolution(h_bulk=0.0)
    with pytest.raises(ParameterError, match="Resolution.degree"):
        Resolution(degree=7)


def test_W_conversion_round_trip():
    W = np.array([0.346, 0.62631, 0.781])
    assert np.allclose(W_from_omega_hat(omega_hat_from_W(W)), W)
    assert omega_hat_from_W(0.5, "fa/ct") == pytest.approx(math.pi)
    assert omega_hat_from_W(0.5, "omega_a/(pi ct)") == pytest.approx(math.pi / 2)


def test_load_config(tmp_path):
    p = write(tmp_path, """
device = "drop_filter"
[lattice]
r_over_a = 0.4
[waveguide]
n_rows = 4
n_cols = 9
[cavity]
N = 4
H = 1
design = ["0110", "1111", "1111", "0110"]
""")
    cfg = load_config(p)
    assert cfg.lattice.r_over_a == 0.4
    assert cfg.waveguide.n_rows == 4
    d = cfg.cavity.pixels
    assert d.shape == (4, 4) and d[0, 0] == 0 and d[1, 0] == 1
    assert cfg.material == Material()


def test_unknown_key_lists_valid_ones(tmp_path):
    p = write(tmp_path, "[lattice]\nradius = 0.3\n")
    with pytest.raises(ConfigError, match=r"unknown key\(s\) 'radius' in \[lattice\]; valid "
                                          r"keys: a, r_over_a"):
        load_config(p)
    p = write(tmp_path, "[lattise]\nr_over_a = 0.3\n")
    with pytest.raises(ConfigError, match=r"'lattise'.*valid tables: material, lattice"):
        load_config(p)


def test_bad_values_in_file_name_file_and_table(tmp_path):
    p = write(tmp_path, "[cavity]\nN = 5\n")
    with pytest.raises(ConfigError, match=r"c.toml: \[cavity\] Cavity.N = 5"):
        load_config(p)
    p = write(tmp_path, "[lattice]\nr_over_a = 0.55\n")
    with pytest.raises(ConfigError, match=r"\[lattice\] Lattice.r_over_a = 0.55"):
        load_config(p)
    p = write(tmp_path, "[lattice\nr = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(p)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.toml")


def test_design_from_files(tmp_path):
    d = np.zeros((4, 4), dtype=np.int8)
    d[0, :] = 1
    np.save(tmp_path / "d.npy", d)
    assert np.array_equal(parse_design("d.npy", 4, tmp_path), d)
    (tmp_path / "d.txt").write_text("0000\n0000\n0000\n1111\n")  # top row first
    assert np.array_equal(parse_design("d.txt", 4, tmp_path), d)
    with pytest.raises(ConfigError, match="neither 'solid'"):
        parse_design("nothing.npy", 4, tmp_path)


def test_examples_load():
    from pathlib import Path

    for p in sorted((Path(__file__).parents[1] / "examples").glob("*.toml")):
        cfg = load_config(p)
        device_layout(cfg)
