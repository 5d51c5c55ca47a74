"""The ``pnc`` command line and the packaging files."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from pncdolfinx.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_pnc_mesh_writes_everything(tmp_path, mesh_cache):
    out = tmp_path / "out"
    rc = main(["mesh", str(ROOT / "examples/small_drop_filter.toml"), "-o", str(out),
               "--cache", str(mesh_cache)])
    assert rc == 0
    for name in ("mesh.msh", "mesh.h5", "mesh.png"):
        assert (out / name).stat().st_size > 10_000, name
    assert "Grid" in (out / "mesh.xdmf").read_text()
    summary = json.loads((out / "mesh.json").read_text())
    assert summary["cells"] > 1000
    for name, area in summary["analytic_areas"].items():
        assert summary["areas"][name] == pytest.approx(area, rel=1e-6)
    assert summary["min_quality_sicn"] > 0.2
    from PIL import Image

    img = np.asarray(Image.open(out / "mesh.png").convert("L"), dtype=float)
    assert img.std() > 20  # not blank: holes, groups and lines are drawn


def test_bad_config_is_one_clear_line(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[lattice]\nr_over_a = 0.5\n")
    proc = subprocess.run([sys.executable, "-m", "pncdolfinx.cli", "mesh", str(cfg), "-o",
                           str(tmp_path / "o")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "Lattice.r_over_a = 0.5 is invalid" in proc.stderr
    cfg.write_text("[cavity]\nN = 6\nH = 9\n")
    proc = subprocess.run([sys.executable, "-m", "pncdolfinx.cli", "mesh", str(cfg)],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2 and "Cavity.H = 9 rows is too large" in proc.stderr


def test_environment_yml_names_conda_forge_stack():
    env = yaml.safe_load((ROOT / "environment.yml").read_text())
    assert env["channels"] == ["conda-forge"]
    deps = " ".join(d for d in env["dependencies"] if isinstance(d, str))
    for pkg in ("fenics-dolfinx", "petsc=*=complex", "slepc", "mpich", "gmsh", "python-gmsh",
                "pyvista", "mpi4py", "python>=3.12"):
        assert pkg in deps, pkg


def test_readme_documents_both_routes_and_ci_calls_its_test_command():
    readme = (ROOT / "README.md").read_text()
    assert "make demo" in readme and "make test" in readme
    assert "environment.yml" in readme and "pip install -e . --no-deps" in readme
    ci = (ROOT / ".ci/run").read_text().strip().splitlines()
    assert ci[-1] == "make test"


def test_import_is_cheap():
    code = ("import sys, pncdolfinx, pncdolfinx.params, pncdolfinx.geometry.layouts, "
            "pncdolfinx.viz; bad = [m for m in ('dolfinx', 'gmsh', 'pyvista', 'matplotlib') "
            "if m in sys.modules]; print(bad); sys.exit(bool(bad))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


FAMILY_TOML = """
device = "{device}"
{table}
[waveguide]
n_rows = 3
n_cols = 9
[cavity]
N = 2
H = 1
design = "solid"
[ports]
sigma_length = 2.0
gamma_out_x = 2.5
[pml]
left = 3
right = 3
bottom = 1
top = 1
[resolution]
h_bulk = 0.15
[mode]
W_target = 0.596
nev = 4
"""
FAMILY_TABLES = {
    "raising_filter": "[raising_filter]\nD = 1",
    "hetero": "[hetero]\n[hetero.lattice]\ninclusion = 'resonant'\ncore_r_over_a = 0.3\n"
              "bridge_width = 0.06\n[hetero.cavity]\nN = 2\nH = 1\ndesign = 'solid'",
}


@pytest.mark.parametrize("device", ["hetero", pytest.param("raising_filter",
                                                           marks=pytest.mark.slow)])
def test_pnc_mode_and_plot_on_a_family(device, tmp_path, mesh_cache):
    """The filled cell's mode, found in a family's device; pictures regenerated from files."""
    cfg = tmp_path / f"{device}.toml"
    cfg.write_text(FAMILY_TOML.format(device=device, table=FAMILY_TABLES[device]))
    out = tmp_path / "out"
    assert main(["mode", str(cfg), "-o", str(out), "--cache", str(mesh_cache)]) == 0
    best = json.loads((out / "mode.json").read_text())["best"]
    # the filled cell one row from the circular-hole guide: its drop-filter mode is at
    # W = 0.5958 (Q ~ 1e3); the second guide (raising) or the second cavity (hetero) move it
    # by less than 0.5% and keep a third of the energy in the cavity
    assert best["W_real"] == pytest.approx(0.5958, rel=5e-3)
    assert best["Q"] > 300 and best["fraction"] > 0.2
    chars = json.loads((out / "mode.json").read_text())["symmetry_characters"]
    assert abs(chars["mirror_x"]) > 0.99  # the cell's monopole: even about its own axis
    (out / "mode_field.png").unlink()
    assert main(["plot", str(out)]) == 0
    assert (out / "mode_field.png").stat().st_size > 10_000
