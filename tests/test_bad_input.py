"""Nothing wrong passes silently: bad designs, corrupt caches, stale resume records, MPI."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, mpiexec, small_optimize_toml

from pncdolfinx.cli import main

SMALL = ROOT / "examples" / "small_drop_filter.toml"


def _config_with_design(tmp_path, design_path) -> Path:
    cfg = tmp_path / "d.toml"
    cfg.write_text(SMALL.read_text().replace('design = "checkerboard"',
                                             f'design = "{design_path}"'))
    return cfg


@pytest.mark.parametrize("content, match", [
    (np.full((6, 6), 0.3), "entries must be 0"),  # was cast to all vacuum
    (np.full((6, 6), 1.9), "entries must be 0"),  # was cast to all solid
    (np.ones((6, 5)), "square 2D array"),
    (np.ones((6, 6, 2)), "square 2D array"),
    (np.array([["a"] * 6] * 6), "square 2D array"),
])
def test_design_arrays_are_checked_before_any_cast(tmp_path, capsys, content, match):
    np.save(tmp_path / "d.npy", content)
    cfg = _config_with_design(tmp_path, tmp_path / "d.npy")
    assert main(["mesh", str(cfg), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert match in err and "d.npy" in err and "Traceback" not in err
    assert not (tmp_path / "o" / "mesh.msh").exists()


@pytest.mark.parametrize("kind", ["pickle", "garbage", "directory", "binary text"])
def test_unreadable_design_files_are_one_line(tmp_path, capsys, kind):
    path = tmp_path / ("d.npy" if kind != "binary text" else "d.txt")
    if kind == "pickle":
        np.save(path, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    elif kind == "garbage":
        path.write_bytes(b"\x93NUMPY garbage")
    elif kind == "directory":
        path.mkdir()
    else:
        path.write_bytes(b"\xff\xfe\x00\x01")
    cfg = _config_with_design(tmp_path, path)
    assert main(["mesh", str(cfg), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(path.name) in err and "Traceback" not in err


def test_corrupt_mesh_cache_is_rebuilt(tmp_path):
    from mpi4py import MPI

    from pncdolfinx.config import load_config
    from pncdolfinx.geometry.devices import device_layout
    from pncdolfinx.meshing import create_mesh

    cfg = load_config(SMALL)
    lay = device_layout(cfg)
    first = create_mesh(lay, cfg.resolution, MPI.COMM_WORLD, cache=tmp_path).summary()
    msh = next(tmp_path.glob("*.msh"))
    raw = bytearray(msh.read_bytes())
    raw[len(raw) // 2: len(raw) // 2 + 8] = b"\x00\xff" * 4  # a few flipped bytes
    msh.write_bytes(bytes(raw))
    with pytest.warns(UserWarning, match="checksum"):
        again = create_mesh(lay, cfg.resolution, MPI.COMM_WORLD, cache=tmp_path).summary()
    assert not again["cached"]
    assert again["cells"] == first["cells"]
    for name, area in again["areas"].items():
        assert area == pytest.approx(first["areas"][name], rel=1e-12)


def test_corrupt_condensed_cache_is_rebuilt(tmp_path, mesh_cache):
    from pncdolfinx.optimize.condensed import CondensedEvaluator
    from pncdolfinx.params import PML, Cavity, DeviceConfig, Resolution, Waveguide

    cfg = DeviceConfig(waveguide=Waveguide(n_cols=9, n_rows=3), cavity=Cavity(N=6, H=1),
                       pml=PML(left=6, right=6, bottom=1, top=1),
                       resolution=Resolution(h_bulk=0.2))
    d = np.ones((6, 6), dtype=np.int8)
    E = CondensedEvaluator(cfg, "sh", 0.5958, cache=tmp_path).evaluate(d).E
    entry = next(tmp_path.glob("condensed-*.npz"))
    entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])  # truncated
    with pytest.warns(UserWarning, match="corrupt"):
        ev = CondensedEvaluator(cfg, "sh", 0.5958, cache=tmp_path)
    assert not ev.precompute_info["cached"]
    assert ev.evaluate(d).E == pytest.approx(E, rel=1e-12)
    assert not list(tmp_path.glob("*.tmp.npz"))  # nothing half-written left behind


def test_spectrum_resume_solves_its_own_range(tmp_path, mesh_cache):
    """A sweep into a folder that holds another range's points solves its own range."""
    from pncdolfinx.config import load_config
    from pncdolfinx.params import Sweep
    from pncdolfinx.spectrum import compute_spectrum

    cfg = load_config(SMALL)
    a = compute_spectrum(cfg, Sweep(W_min=0.60, W_max=0.61, n_points=3, max_solves=3),
                         cache=mesh_cache, outdir=tmp_path)
    with (tmp_path / "points.jsonl").open("a") as f:  # malformed records are skipped
        f.write("[1, 2]\n" + json.dumps({"key": "x", "point": {}}) + "\n{\"key\": 1}\n")
    b = compute_spectrum(cfg, Sweep(W_min=0.58, W_max=0.59, n_points=3, max_solves=3),
                         cache=mesh_cache, outdir=tmp_path)
    assert np.allclose(a.W, [0.60, 0.605, 0.61]) and np.allclose(b.W, [0.58, 0.585, 0.59])
    c = compute_spectrum(cfg, Sweep(W_min=0.60, W_max=0.61, n_points=3, max_solves=3),
                         cache=mesh_cache, outdir=tmp_path)  # resumed: nothing solved again
    assert np.array_equal(c.T, a.T)


@pytest.mark.mpi
def test_error_on_one_rank_ends_the_mpi_run(tmp_path):
    """``pnc mesh -o FILE`` on 2 ranks: rank 0 fails alone; the run ends, one message."""
    exe = mpiexec()
    if exe is None:
        pytest.skip("mpiexec not found")
    target = tmp_path / "a_file"
    target.write_text("not a folder")
    proc = subprocess.run([exe, "-n", "2", sys.executable, "-m", "pncdolfinx.cli", "mesh",
                           str(SMALL), "-o", str(target), "--cache", str(tmp_path / "c")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert proc.stderr.count("pnc mesh: error:") == 1, proc.stderr
    assert "a_file" in proc.stderr


def test_too_coarse_a_mesh_for_the_frequency_is_refused(tmp_path, capsys):
    cfg = tmp_path / "w.toml"
    cfg.write_text(SMALL.read_text() + "\n[spectrum]\nW_min = 2.9\nW_max = 3.0\n")
    assert main(["spectrum", str(cfg), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "elements per shear wavelength at W = 3" in err and "h_bulk" in err
    assert not (tmp_path / "o" / "points.jsonl").exists()


def test_frequencies_outside_the_gap_are_warned(tmp_path, capsys, mesh_cache):
    from pncdolfinx.config import load_config
    from pncdolfinx.resonance import gap_warning

    cfg = load_config(SMALL)
    assert gap_warning(cfg, "sh", 0.60, 0.62, cache=mesh_cache) is None
    warn = gap_warning(cfg, "sh", 0.30, 0.31, cache=mesh_cache)
    assert warn.startswith("warning:") and "outside the complete sh band gaps" in warn


def test_more_generations_extend_a_run_on_resume(tmp_path):
    from pncdolfinx.config import load_config
    from pncdolfinx.optimize.run import Optimization, run_key

    cfg = load_config(SMALL)
    a = Optimization(N=6, generations=3)
    assert run_key(cfg, a) == run_key(cfg, Optimization(N=6, generations=30,
                                                        refine_generations=7))
    # without a stage 2 the pixel grid is N, not 2N: another discretisation, another run
    assert run_key(cfg, a) != run_key(cfg, Optimization(N=6, generations=3,
                                                        refine_generations=0))
    assert run_key(cfg, a) != run_key(cfg, Optimization(N=6, generations=3, W=0.61))
    assert run_key(cfg, a) != run_key(cfg, Optimization(N=6, generations=3, seed=4))


@pytest.mark.parametrize("content", ["{", "{}", "[1, 2]", '{"W": [1], "T": "x"}', "7"])
def test_pnc_plot_on_broken_results_is_one_line(tmp_path, capsys, content):
    (tmp_path / "spectrum.json").write_text(content)
    assert main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "spectrum.json" in err and "Traceback" not in err


def test_pnc_plot_on_an_object_npz_is_one_line(tmp_path, capsys):
    np.savez(tmp_path / "best_design.npz", design=np.array([{"a": 1}], dtype=object),
             fitness=0.5)
    assert main(["plot", str(tmp_path)]) == 2
    assert "best_design.npz" in capsys.readouterr().err


def test_optimizing_a_device_without_a_design_cell_is_refused(tmp_path, capsys):
    cfg = tmp_path / "w.toml"
    cfg.write_text('device = "waveguide_supercell"\n[optimize]\nW = 0.6\nN = 8\n')
    assert main(["optimize", str(cfg), "-o", str(tmp_path / "o")]) == 2
    assert "no design cell to optimize" in capsys.readouterr().err


@pytest.mark.parametrize("command, text, match", [
    ("mesh", b"\xff\xfe[lattice]\n", "utf-8"),
    ("mesh", b"[lattice\nr_over_a = 0.4\n", "TOML"),
    ("optimize", b"[optimize]\nN = [1, 2]\n", "Optimization.N"),
    ("optimize", b"[optimize]\nmethod = 'newton'\n", "Optimization.method"),
    ("optimize", b"[optimize]\nq_smooth = [-1.0]\n", "Optimization.q_smooth"),
    ("spectrum", b"[spectrum]\nn_points = 2.5\n", "Sweep.n_points"),
    ("mesh", b"[resolution]\nh_bulk = -1\n", "Resolution.h_bulk"),
    ("mesh", b"[pml]\norder = 0\n", "PML.order"),
    ("mesh", b"[material]\nrho = 0\n", "Material.rho"),
    ("mesh", b"[cavity]\nN = 7\n", "Cavity.N"),
    ("mesh", b"[waveguide]\nw = -1.0\n", "Waveguide.w"),
    ("mesh", b"[nonsense]\na = 1\n", "nonsense"),
])
def test_bad_configs_are_one_line(tmp_path, capsys, command, text, match):
    cfg = tmp_path / "bad.toml"
    cfg.write_bytes(text)
    assert main([command, str(cfg), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert match.lower() in err.lower() and "Traceback" not in err, err


def test_config_that_is_a_directory_is_one_line(tmp_path, capsys):
    (tmp_path / "d.toml").mkdir()
    assert main(["mesh", str(tmp_path / "d.toml"), "-o", str(tmp_path / "o")]) == 2
    assert "d.toml" in capsys.readouterr().err


def test_a_mesh_far_too_fine_is_refused_before_gmsh_runs(tmp_path, capsys):
    cfg = tmp_path / "fine.toml"
    cfg.write_text(SMALL.read_text().replace("h_bulk = 0.15", "h_bulk = 0.0001"))
    assert main(["mesh", str(cfg), "-o", str(tmp_path / "o"), "--cache",
                 str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "h_bulk = 0.0001" in err and "triangles" in err
    assert not list(tmp_path.glob("c/*.msh"))


def test_the_cell_estimate_is_close_to_gmsh(mesh_cache):
    from mpi4py import MPI

    from pncdolfinx.config import load_config
    from pncdolfinx.geometry.devices import device_layout
    from pncdolfinx.meshing import create_mesh, estimated_cells

    cfg = load_config(SMALL)
    lay = device_layout(cfg)
    cells = create_mesh(lay, cfg.resolution, MPI.COMM_WORLD, cache=mesh_cache).summary()["cells"]
    assert 0.25 * cells < estimated_cells(lay, cfg.resolution) < cells  # a lower estimate


@pytest.mark.mpi
@pytest.mark.slow
@pytest.mark.parametrize("evaluator", ["pixel", "condensed"])
def test_two_evaluation_groups_with_a_cold_cache(tmp_path, evaluator):
    """Both groups build the same condensed precomputation at once: no collision."""
    exe = mpiexec()
    if exe is None:
        pytest.skip("mpiexec not found")
    cfg = tmp_path / "o.toml"
    cfg.write_text(small_optimize_toml(6, f"""W = 0.5958
N = 6
generations = 2
refine_generations = 1
population = 6
evaluator = "{evaluator}"
"""))
    out = tmp_path / "out"
    proc = subprocess.run([exe, "-n", "2", sys.executable, "-m", "pncdolfinx.cli", "optimize",
                           str(cfg), "-o", str(out), "--cache", str(tmp_path / "cold"),
                           "--no-spectrum"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads((out / "result.json").read_text())["best_fitness"] < 2
    assert not list((tmp_path / "cold").glob("*.tmp*"))
