"""Complex-frequency cavity modes: symmetry, Q against spectral estimates, errors, CLI."""

import itertools
import json
import re
from dataclasses import replace

import numpy as np
import pytest
from conftest import tiny_filter

from pncdolfinx.analysis.symmetry import (
    cavity_mirror,
    cavity_parity,
    parity_label,
    symmetry_characters,
)
from pncdolfinx.cli import main
from pncdolfinx.geometry.layouts import point_defect
from pncdolfinx.meshing import create_mesh
from pncdolfinx.params import (
    PML,
    Cavity,
    DeviceConfig,
    Lattice,
    Material,
    ModeSearch,
    ParameterError,
    Resolution,
    Sweep,
    Waveguide,
)
from pncdolfinx.solvers.harmonic import HarmonicProblem
from pncdolfinx.solvers.modes import ModeNotFoundError, complex_modes

LAM = Material().lam_hat
FILLED = Cavity(N=2, design=np.ones((2, 2)))


@pytest.fixture(scope="module")
def defect_mesh(mesh_cache):
    lay = point_defect(Lattice(), FILLED, n_cells=3, pml=2)
    return create_mesh(lay, Resolution(h_bulk=0.15), cache=mesh_cache)


GRID = np.array([(x, y) for x in np.linspace(-2.4, 2.4, 33) for y in np.linspace(-2.4, 2.4, 33)])


@pytest.mark.parametrize(("pol", "W", "expected"), [
    ("sh", 0.594, {"mirror_x": 1, "mirror_y": 1, "diagonal": 1}),  # A1, the monopole
    ("sh", 0.418, {"mirror_x": -1, "mirror_y": -1, "diagonal": 1}),
    ("inplane", 0.565, {"mirror_x": 1, "mirror_y": 1, "diagonal": -1}),
])
def test_cavity_modes_belong_to_irreducible_representations(defect_mesh, pol, W, expected):
    hp = HarmonicProblem(defect_mesh, polarization=pol, lam_hat=LAM)
    mode = complex_modes(hp, W, nev=3)[0]
    assert abs(mode.W.real - W) < 2e-3
    assert mode.W.imag > 0  # e^{+i omega t}: a leaking mode decays in time
    assert mode.Q > 1e4  # confined by the gap, 3 rings of holes
    chars = symmetry_characters(mode.u, GRID, pol)
    for op, sign in expected.items():
        assert chars[op] == pytest.approx(sign, abs=1e-4), (op, chars)
    # the cavity parity (the mirror through the cavity, sampled in its solid pixels alone)
    # is the character of mirror_x found on the grid about the whole defect
    lay = point_defect(Lattice(), FILLED, n_cells=3, pml=2)
    (c,) = [cavity_mirror(lay)]
    assert c == pytest.approx(0.0)
    p = cavity_parity(mode.u, lay.cavities[0], pol, c)
    assert p == pytest.approx(expected["mirror_x"], abs=1e-4)
    assert parity_label(p) == ("even" if expected["mirror_x"] > 0 else "odd")
    far = replace(lay.cavities[0], x0=40.0)  # a cell outside the mesh: an error, not "mixed"
    with pytest.raises(RuntimeError, match="lies in the field's mesh"):
        cavity_parity(mode.u, far, pol, 40.5)


def small_filter():
    # 4 rows: two rows of holes above the filled cell keep Q above 1e3 (3 rows: Q = 900)
    return DeviceConfig(waveguide=Waveguide(n_cols=9, n_rows=4),
                        cavity=Cavity(N=2, H=1, design=np.ones((2, 2))),
                        pml=PML(left=6, right=6, bottom=1, top=1),
                        resolution=Resolution(h_bulk=0.15))


@pytest.mark.slow
def test_eigenvalue_q_agrees_with_spectral_q(mesh_cache, tmp_path):
    from pncdolfinx.spectrum import DeviceModel, compute_spectrum

    cfg = small_filter()
    model = DeviceModel(cfg, "sh", cache=mesh_cache)
    mode = complex_modes(model.device, 0.596, nev=4)[0]
    w0, gamma = mode.W.real, mode.W.real / mode.Q
    assert 1e3 < mode.Q < 1e4  # the test cavity of the issue
    sweep = Sweep(W_min=w0 - 12 * gamma, W_max=w0 + 12 * gamma, n_points=17, max_solves=60)
    spec = compute_spectrum(cfg, sweep, model=model, outdir=tmp_path)
    (res,) = [r for r in spec.resonances if r.kind == "dip"]
    est = spec.q_estimates[0]
    q_eig = est["eigen"]["Q"]
    assert q_eig == pytest.approx(mode.Q, rel=1e-6)
    for how in ("fwhm", "fano", "rational", "intensity"):
        assert est[how]["Q"] == pytest.approx(q_eig, rel=0.05), (how, est)
    assert est["rational"]["W0"] == pytest.approx(w0, rel=1e-6)  # same pole, two methods
    assert res.samples_in_fwhm >= 5
    saved = json.loads(spec.save(tmp_path / "s.json").read_text())
    assert saved["q_estimates"][0]["eigen"]["Q"] == pytest.approx(q_eig)


@pytest.mark.slow
def test_optimizers_model_has_its_own_eigenfrequencies(mesh_cache, tmp_path):
    """The glued (pixel) model's complex eigenfrequency is the pole of its own spectrum.

    Its sweep is seeded by it and reports it resolved; against the remeshed device the
    filled cell's mode agrees within the discretization error.
    """
    from pncdolfinx.optimize.pixels import PixelEvaluator
    from pncdolfinx.spectrum import DeviceModel, compute_spectrum

    # the smallest drop filter: its filled-cell mode leaks (Q ~ 60), which suffices here
    cfg = tiny_filter(2, np.ones((2, 2)))
    N = 6
    solid = np.ones((N, N), dtype=np.int8)
    ev = PixelEvaluator(replace(cfg, cavity=Cavity(N=N, H=1)), "sh", 0.596, grid=N,
                        cache=mesh_cache)
    glued = ev.glued_device(solid)
    mode = glued.modes(0.596, nev=4)[0]
    assert mode.fraction > 0.3 and 30 < mode.Q < 300
    assert mode.parity == pytest.approx(1.0, abs=1e-3)  # the filled cell's monopole: even
    w0, gamma = mode.W.real, mode.W.real / mode.Q
    sweep = Sweep(W_min=w0 - 3 * gamma, W_max=w0 + 3 * gamma, n_points=9, max_solves=24)
    spec = compute_spectrum(cfg, sweep, model=glued, outdir=tmp_path)
    assert spec.modes and spec.modes[0]["W_real"] == pytest.approx(w0, rel=1e-9)
    assert spec.modes[0]["resolved"]
    # the AAA pole of the sampled output amplitude: the same pole, found another way
    pole = min(spec.poles, key=lambda p: abs(p["W0"] - w0))
    assert pole["W0"] == pytest.approx(w0, rel=1e-6)
    assert pole["Q"] == pytest.approx(mode.Q, rel=1e-3)
    full = DeviceModel(cfg, "sh", cache=mesh_cache, reference=False).modes(0.596, nev=4)[0]
    assert full.W.real == pytest.approx(w0, rel=2e-3)  # the remeshed device: within the
    assert full.Q == pytest.approx(mode.Q, rel=0.05)  # discretization error
    assert full.parity == pytest.approx(1.0, abs=1e-2)  # (its gmsh mesh is not symmetric)


def test_target_outside_gap_and_no_mode(mesh_cache, tmp_path):
    from pncdolfinx.resonance import find_modes

    cfg = DeviceConfig(cavity=FILLED, resolution=Resolution(h_bulk=0.15))
    with pytest.raises(ParameterError, match=r"W = 0.9 lies outside the complete sh band gaps"):
        find_modes(cfg, ModeSearch(W_target=0.9, model="crystal"), cache=mesh_cache)
    # inside the gap but far from every defect mode of the filled cell: no cavity mode
    with pytest.raises(ModeNotFoundError, match="no cavity mode near W = 0.5"):
        find_modes(cfg, ModeSearch(W_target=0.5, model="crystal", nev=2), cache=mesh_cache)


def test_pnc_mode_and_plot(tmp_path, mesh_cache):
    cfg = tmp_path / "m.toml"
    cfg.write_text('[cavity]\nN = 2\ndesign = "solid"\n[resolution]\nh_bulk = 0.15\n'
                   '[mode]\nW_target = 0.594\nmodel = "crystal"\nnev = 3\n')
    out = tmp_path / "o"
    assert main(["mode", str(cfg), "-o", str(out), "--cache", str(mesh_cache)]) == 0
    data = json.loads((out / "mode.json").read_text())
    assert data["best"]["Q"] > 1e4
    assert data["symmetry_characters"]["diagonal"] == pytest.approx(1.0, abs=1e-4)
    png = out / "mode_field.png"
    first = png.stat().st_size
    from PIL import Image

    img = np.asarray(Image.open(png).convert("L"), dtype=float)
    assert first > 20_000 and img.std() > 20  # a picture, not a blank canvas
    png.unlink()
    assert main(["plot", str(out)]) == 0  # regenerated from mode_field.npz, no solving
    assert png.stat().st_size > 20_000
    assert (out / "mode_field.xdmf").exists()
    fe = np.asarray(Image.open(out / "mode_field_fe.png").convert("L"), dtype=float)
    assert fe.std() > 20  # the pyvista rendering of the FE field is not blank
    assert main(["plot", str(tmp_path / "nothing")]) == 2


@pytest.mark.slow
def test_a_device_meshed_as_mirror_halves_has_exactly_even_and_odd_modes(mesh_cache):
    """[resolution] mirror: the cavity's parity is +-1 to round-off (a gmsh mesh of the
    whole device only approximates it), and the modes are those of the whole mesh within
    the discretization error."""
    from pncdolfinx.spectrum import DeviceModel

    cfg = small_filter()
    halves = replace(cfg, resolution=replace(cfg.resolution, mirror=True))
    whole = DeviceModel(cfg, "sh", cache=mesh_cache, reference=False).modes(0.596, nev=4)
    mirrored = DeviceModel(halves, "sh", cache=mesh_cache, reference=False).modes(0.596, nev=4)
    assert len(mirrored) >= 4 and all(abs(abs(m.parity) - 1) < 1e-10 for m in mirrored)
    a, b = whole[0], mirrored[0]  # the filled cell's monopole
    assert b.fraction > 0.3 and b.parity > 0
    assert b.W.real == pytest.approx(a.W.real, rel=1e-3)
    assert b.Q == pytest.approx(a.Q, rel=0.05)
    assert a.parity == pytest.approx(1.0, abs=1e-2)


@pytest.mark.slow
def test_pair_modes_script_gives_each_models_modes_with_their_parity(tmp_path, mesh_cache,
                                                                     capsys):
    """examples/paper/pair_modes.py: the modes of a committed design on the models named,
    each with its parity (exact on the mirror-half mesh); bad input is one clear line."""
    import importlib.util

    from conftest import ROOT, tiny_optimize_toml

    spec = importlib.util.spec_from_file_location(
        "pair_modes", ROOT / "examples" / "paper" / "pair_modes.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    cfg = tmp_path / "t.toml"
    cfg.write_text(tiny_optimize_toml(6, "W = 0.596\nN = 6\n"))
    design = tmp_path / "d.txt"
    design.write_text("\n".join(["111111"] * 6) + "\n")
    args = [str(cfg), str(design), "--cache", str(mesh_cache), "--nev", "3"]
    assert script.main([*args, "remeshed_sym", "optimizer", "optimizer_sym"]) == 0
    out = capsys.readouterr().out
    assert out.count(" dofs, ") == 3
    assert out.index("remeshed_sym (") < out.index("optimizer (") < out.index("optimizer_sym (")
    # the mirror-half models (the optimizer's: its exterior) have exactly even or odd modes
    for sym in (out.split("optimizer (")[0], out.split("optimizer_sym (")[1]):
        values = [float(v) for v in re.findall(r"(?:even|odd) ([+-]\d\.\d{4})", sym)]
        assert len(values) >= 3 and all(abs(abs(v) - 1) < 1e-4 for v in values)
        assert re.search(r"W0 0\.59\d{5}  Q \S+  \d+% in the cavity, even \+1\.0000", sym)
    with pytest.raises(SystemExit):
        script.main([*args, "p4"])
    assert "unknown model(s) p4" in capsys.readouterr().err
    assert script.main([str(tmp_path / "none.toml"), str(design), "remeshed"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "none.toml" in err and "Traceback" not in err


def test_mirror_models_of_a_device_without_the_mirror_are_one_line(tmp_path, capsys):
    """pair_modes.py and converge.py refuse a *_sym model of a lopsided device before any
    work: one line naming the config, the model and the missing mirror, no output."""
    import importlib.util

    from conftest import ROOT, tiny_optimize_toml

    cfg = tmp_path / "t.toml"
    cfg.write_text(tiny_optimize_toml(6, "W = 0.596\nN = 6\n").replace("left = 2", "left = 3"))
    design = tmp_path / "d.txt"
    design.write_text("\n".join(["111111"] * 6) + "\n")
    for name, model in itertools.product(("pair_modes", "converge"), ("h_sym", "optimizer_sym")):
        spec = importlib.util.spec_from_file_location(
            name, ROOT / "examples" / "paper" / f"{name}.py")
        script = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(script)
        res = tmp_path / "res"
        args = ([str(cfg), str(design), "remeshed", model] if name == "pair_modes" else
                [str(cfg), str(res), "--models", f"remeshed,{model}", "--design", str(design)])
        assert script.main(args) == 2
        out = capsys.readouterr()
        (line,) = out.err.strip().splitlines()
        assert line.startswith(f"error: {cfg}: --models {model}: ")
        assert "own mirror image about the vertical line" in line
        assert " dofs" not in out.out and not res.exists()
