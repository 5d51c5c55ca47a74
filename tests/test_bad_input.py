"""Nothing wrong passes silently: bad designs, corrupt caches, stale resume records, MPI."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, mpiexec, tiny_filter, tiny_optimize_toml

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


@pytest.mark.slow
def test_corrupt_condensed_cache_is_rebuilt(tmp_path, mesh_cache):
    from pncdolfinx.optimize.condensed import CondensedEvaluator
    cfg = tiny_filter(6)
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
    # the pixel grid the cavity is meshed on: the default 2N is the same run, 4N another
    assert run_key(cfg, a) == run_key(cfg, Optimization(N=6, generations=3, pixel_grid=12))
    assert run_key(cfg, a) != run_key(cfg, Optimization(N=6, generations=3, pixel_grid=24))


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


def test_a_negative_seed_override_is_one_line(tmp_path, capsys):
    cfg = tmp_path / "d.toml"
    cfg.write_text('device = "drop_filter"\n[optimize]\nW = 0.6\nN = 8\n')
    assert main(["optimize", str(cfg), "-o", str(tmp_path / "o"), "--seed", "-1"]) == 2
    err = capsys.readouterr().err
    assert "Optimization.seed" in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()  # refused before any work


def _bad_config_error(tmp_path, capsys, command: str, text: bytes) -> str:
    """Run ``pnc COMMAND`` on a config of these bytes; it must exit 2: its stderr."""
    cfg = tmp_path / "bad.toml"
    cfg.write_bytes(text)
    assert main([command, str(cfg), "-o", str(tmp_path / "o")]) == 2
    return capsys.readouterr().err


@pytest.mark.parametrize("command, text, match", [
    ("mesh", b"\xff\xfe[lattice]\n", "utf-8"),
    ("mesh", b"[lattice\nr_over_a = 0.4\n", "TOML"),
    ("optimize", b"[optimize]\nN = [1, 2]\n", "Optimization.N"),
    ("optimize", b"[optimize]\nmethod = 'newton'\n", "Optimization.method"),
    ("optimize", b"[optimize]\nq_smooth = [-1.0]\n", "Optimization.q_smooth"),
    ("optimize", b"[optimize]\npolish_rounds = -3\n", "Optimization.polish_rounds"),
    ("optimize", b"[optimize]\npolish_q = 'high'\n", "Optimization.polish_q"),
    ("optimize", b"[optimize]\nseed = -1\n", "Optimization.seed"),
    ("optimize", b"[optimize]\nN = 30\npixel_grid = 90\n", "Optimization.pixel_grid"),
    ("optimize", b"[optimize]\npixel_grid = 120\nevaluator = 'full'\n",
     "Optimization.pixel_grid"),
    ("spectrum", b"[spectrum]\nn_points = 2.5\n", "Sweep.n_points"),
    ("mesh", b"[resolution]\nh_bulk = -1\n", "Resolution.h_bulk"),
    ("mesh", b"[pml]\norder = 0\n", "PML.order"),
    ("mesh", b"[material]\nrho = 0\n", "Material.rho"),
    ("mesh", b"[cavity]\nN = 7\n", "Cavity.N"),
    ("mesh", b"[waveguide]\nw = -1.0\n", "Waveguide.w"),
    ("mesh", b"[nonsense]\na = 1\n", "nonsense"),
])
def test_bad_configs_are_one_line(tmp_path, capsys, command, text, match):
    err = _bad_config_error(tmp_path, capsys, command, text)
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
    cfg.write_text(tiny_optimize_toml(6, f"""W = 0.5958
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


# ------------------------------------------------------------------ parameters and paths
@pytest.mark.parametrize("command, text, match", [
    ("spectrum", b"[spectrum]\nmax_solves = 1.5\n", "Sweep.max_solves"),
    ("optimize", b"[optimize]\ngenerations = 2.5\n", "Optimization.generations"),
    ("bands", b"[bands]\nn_bands = 2.5\n", "Bands.n_bands"),
    ("mode", b"[mode]\nnev = 1.5\n", "ModeSearch.nev"),
    ("mesh", b"[resolution]\nligament_elements = 1.5\n", "Resolution.ligament_elements"),
])
def test_counts_are_called_integers_not_lattice_cells(tmp_path, capsys, command, text, match):
    err = _bad_config_error(tmp_path, capsys, command, text)
    assert match in err and "integer" in err and "lattice cells" not in err, err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


@pytest.mark.parametrize("text, match", [
    (b"[lattice]\nr_over_a = [0.4]\n", "Lattice.r_over_a"),
    (b"[material]\nrho = 'heavy'\n", "Material.rho"),
    (b"[waveguide]\nn_rows = true\n", "Waveguide.n_rows"),
])
def test_wrong_types_are_one_line(tmp_path, capsys, text, match):
    err = _bad_config_error(tmp_path, capsys, "mesh", text)
    assert match in err and "Traceback" not in err, err


@pytest.mark.parametrize("where", ["file", "under a file", "under /proc"])
def test_output_paths_that_cannot_be_folders_are_one_line(tmp_path, capsys, where):
    blocker = tmp_path / "plain"
    blocker.write_text("x")
    out = {"file": blocker, "under a file": blocker / "sub",
           "under /proc": Path("/proc/pncdolfinx-test")}[where]
    assert main(["mesh", str(SMALL), "-o", str(out), "--cache", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert str(out) in err or str(blocker) in err, err
    assert "Traceback" not in err and "gmsh" not in err.lower()


def test_a_cache_path_that_is_a_file_is_one_line(tmp_path, capsys):
    cache = tmp_path / "cache"
    cache.write_text("x")
    assert main(["mesh", str(SMALL), "-o", str(tmp_path / "o"), "--cache", str(cache)]) == 2
    err = capsys.readouterr().err
    assert "cache" in err and "Traceback" not in err and "gmsh failed" not in err, err


def test_pnc_plot_on_a_plain_file_is_one_line(tmp_path, capsys):
    f = tmp_path / "notes.txt"
    f.write_text("hello")
    assert main(["plot", str(f)]) == 2
    err = capsys.readouterr().err
    assert "notes.txt" in err and "does not exist" not in err and "Traceback" not in err, err


# ------------------------------------------------------------------ damaged caches
@pytest.mark.slow
@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_truncated_or_garbage_mesh_cache_is_rebuilt(tmp_path, damage):
    from mpi4py import MPI

    from pncdolfinx.config import load_config
    from pncdolfinx.geometry.devices import device_layout
    from pncdolfinx.meshing import create_mesh

    cfg = load_config(SMALL)
    lay = device_layout(cfg)
    first = create_mesh(lay, cfg.resolution, MPI.COMM_WORLD, cache=tmp_path).summary()
    msh = next(tmp_path.glob("*.msh"))
    raw = msh.read_bytes()
    msh.write_bytes(raw[: len(raw) // 3] if damage == "truncated" else b"$MeshFormat garbage")
    with pytest.warns(UserWarning, match="checksum"):
        again = create_mesh(lay, cfg.resolution, MPI.COMM_WORLD, cache=tmp_path).summary()
    assert not again["cached"] and again["cells"] == first["cells"]


@pytest.mark.slow
def test_flipped_bytes_in_the_condensed_cache_are_caught(tmp_path, mesh_cache):
    from pncdolfinx.optimize.condensed import CondensedEvaluator
    cfg = tiny_filter(6)
    d = np.ones((6, 6), dtype=np.int8)
    E = CondensedEvaluator(cfg, "sh", 0.5958, cache=tmp_path).evaluate(d).E
    entry = next(tmp_path.glob("condensed-*.npz"))
    np.savez(entry.with_suffix(".tmp.npz"), **{k: v for k, v in np.load(entry).items()})
    with np.load(entry) as z:
        arrays = dict(z)
    name = next(k for k, v in arrays.items() if v.dtype == complex and v.size > 4)
    arrays[name] = arrays[name].copy()
    arrays[name].flat[3] *= 1.0001  # a wrong number, in a valid file
    np.savez(entry, **arrays)
    entry.with_suffix(".tmp.npz").unlink()
    with pytest.warns(UserWarning, match="corrupt"):
        ev = CondensedEvaluator(cfg, "sh", 0.5958, cache=tmp_path)
    assert not ev.precompute_info["cached"]
    assert ev.evaluate(d).E == pytest.approx(E, rel=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["list", "no W", "cut line", "wrong number"])
def test_damaged_spectrum_records_are_solved_again(tmp_path, mesh_cache, damage):
    from pncdolfinx.config import load_config
    from pncdolfinx.params import Sweep
    from pncdolfinx.spectrum import compute_spectrum

    cfg = load_config(SMALL)
    sweep = Sweep(W_min=0.60, W_max=0.61, n_points=3, max_solves=3)
    for d in ("ref", "run"):
        (tmp_path / d).mkdir()
    ref = compute_spectrum(cfg, sweep, cache=mesh_cache, outdir=tmp_path / "ref")
    out = tmp_path / "run"
    compute_spectrum(cfg, sweep, cache=mesh_cache, outdir=out)
    pts = out / "points.jsonl"
    lines = pts.read_text().splitlines()
    rec = json.loads(lines[1])
    if damage == "list":
        lines[1] = "[1, 2]"
    elif damage == "no W":
        rec["point"].pop("W")
        lines[1] = json.dumps(rec)
    elif damage == "wrong number":  # valid JSON, caught by the record's checksum
        rec["point"]["phi_out"] *= 1.01
        lines[1] = json.dumps(rec)
    else:
        lines = [*lines[:-1], lines[-1][: len(lines[-1]) // 2]]
    pts.write_text("\n".join(lines) + ("" if damage == "cut line" else "\n"))
    said = []
    again = compute_spectrum(cfg, sweep, cache=mesh_cache, outdir=out, progress=said.append)
    assert np.allclose(again.W, ref.W) and np.allclose(again.T, ref.T, rtol=1e-10)
    warned = [m for m in said if "damaged record" in m]
    if damage == "cut line":  # what a kill leaves: not reported
        assert warned == []
    else:  # reported, never left out silently
        assert warned == [f"warning: {pts}: 1 damaged record(s) left out (line(s) 2): "
                          "their frequencies are solved again"]
    for line in pts.read_text().splitlines()[-1:]:
        json.loads(line)  # the re-solved record starts on a line of its own


# ------------------------------------------------------------------ GA checkpoints and logs
def _driver():
    from test_optimize import run

    return run


def test_checkpoint_that_is_a_directory_is_one_line(tmp_path, capsys):
    cfg = tmp_path / "o.toml"
    cfg.write_text(tiny_optimize_toml(6, "W = 0.5958\nN = 6\ngenerations = 1\n"))
    out = tmp_path / "out"
    (out / "checkpoint.json").mkdir(parents=True)
    assert main(["optimize", str(cfg), "-o", str(out), "--resume", "--no-spectrum",
                 "--cache", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "checkpoint.json" in err and "Traceback" not in err, err


def test_a_corrupted_checkpoint_is_refused_and_a_rerun_is_exact(tmp_path):
    from pncdolfinx.optimize.checkpoint import CheckpointError

    run = _driver()
    ref = run(tmp_path / "ref")
    out = tmp_path / "run"
    run(out, stop_after=5)
    ckpt = out / "checkpoint.json"
    text = ckpt.read_text()
    ckpt.write_text(text.replace('"generation": 5', '"generation": 4', 1)
                    if '"generation": 5' in text else text[:-20])
    with pytest.raises(CheckpointError, match=r"checkpoint\.json is corrupted.*Delete it"):
        run(out, resume=True)
    ckpt.unlink()  # as the message says: the rerun reuses the logged evaluations
    again = run(out)
    assert again.history == ref.history and np.array_equal(again.best_design,
                                                           ref.best_design)


def test_a_damaged_evaluation_log_is_reported_and_resumed_exactly(tmp_path):
    run = _driver()
    ref = run(tmp_path / "ref")
    out = tmp_path / "run"
    run(out, stop_after=5)
    log = out / "evaluations-0.jsonl"
    lines = log.read_text().splitlines()
    lines[2] = lines[2].replace('"fitness": ', '"fitness": 1', 1)  # a wrong, valid number
    lines[4] = "{broken"
    log.write_text("\n".join(lines) + "\n")
    said = []
    resumed = run(out, resume=True, progress=said.append)
    assert resumed.history == ref.history
    warn = [s for s in said if s.startswith("warning:")]
    assert len(warn) == 1 and "2 damaged line(s)" in warn[0] and "line 3, 5" in warn[0]
    # the minutes of a stage's set-up (condensations) are announced, not silent
    assert any("setting up the evaluator" in s for s in said)
    assert any("evaluator ready in" in s for s in said)


def test_the_set_up_note_counts_cached_condensations():
    from types import SimpleNamespace as NS

    from pncdolfinx.optimize.run import _setup_note

    cold, warm = NS(precompute_info={"cached": False}), NS(precompute_info={"cached": True})
    assert _setup_note(NS(main=warm, sides=[cold, warm])) == \
        " (3 condensation(s): 1 made here, 2 from the cache)"
    assert _setup_note(cold) == " (1 condensation(s): 1 made here, 0 from the cache)"
    # one the other group of this run condensed is not counted as found in the cache
    other = NS(precompute_info={"cached": True, "other_group": True})
    assert _setup_note(NS(main=cold, sides=[other, cold])) == \
        " (3 condensation(s): 2 made here, 1 by another evaluation group, 0 from the cache)"
    assert _setup_note(NS()) == ""  # an evaluator without a precomputation

    class Wrapper:  # as SidebandEvaluator: hands every other attribute on to its main
        def __init__(self, main, sides):
            self.main, self.sides = main, sides

        def __getattr__(self, name):
            return getattr(self.main, name)

    cold2 = NS(precompute_info={"cached": False})
    assert _setup_note(Wrapper(warm, [cold, cold2])) == \
        " (3 condensation(s): 2 made here, 1 from the cache)"  # the target counted once


def test_the_set_up_tells_of_each_frequency_as_it_is_done():
    """One evaluation group: a line per frequency (the minutes of a cold set-up are not
    silent), saying which condensations were made and which were read from the cache."""
    from types import SimpleNamespace as NS

    from pncdolfinx.optimize.run import _shared_setup

    said = []
    built = _shared_setup(lambda W: NS(precompute_info={"cached": W != 0.5}, W=W),
                          [0.5, 0.49, 0.51], None, None, shared=True, progress=said.append)
    assert [b.W for b in built] == [0.5, 0.49, 0.51] and len(said) == 3
    assert "W = 0.5 (target, 1 of 3) set up in" in said[0]
    assert said[0].endswith("its condensation made")
    assert "W = 0.49 (sideband, 2 of 3)" in said[1]
    assert said[1].endswith("its condensation read from the cache")
    said.clear()  # an evaluator without a condensation (the full one) is only timed
    _shared_setup(lambda W: NS(), [0.5], None, None, shared=False, progress=said.append)
    assert len(said) == 1 and said[0].endswith(" s"), said


@pytest.mark.mpi
def test_a_damaged_evaluation_log_on_two_ranks_does_not_hang(tmp_path):
    from conftest import run_mpi
    from test_optimize import SCRIPT

    ref = run_mpi(SCRIPT, n=2, args=(str(tmp_path / "ref"), "0"))
    out = tmp_path / "run"
    run_mpi(SCRIPT, n=2, args=(str(out), "0"))
    for log in out.glob("evaluations-*.jsonl"):
        lines = log.read_text().splitlines()
        lines[1] = "{broken"
        log.write_text("\n".join(lines) + "\n")
    (out / "checkpoint.json").unlink()  # rerun from the seed over the damaged logs
    again = run_mpi(SCRIPT, n=2, args=(str(out), "0"), timeout=120)
    assert again == ref


def test_kill_during_stage_two_then_resume_is_exact(tmp_path):
    """kill -9 inside the refined stage (2N x 2N); the resumed run equals an unbroken one."""
    import signal
    import time

    from test_optimize import factory

    from pncdolfinx.optimize.run import Optimization, run_optimization
    from pncdolfinx.params import DeviceConfig

    opt = Optimization(N=8, generations=4, refine_generations=8, population=10, seed=5)

    def go(out, **kw):
        from mpi4py import MPI

        return run_optimization(DeviceConfig(), opt, comm=MPI.COMM_WORLD, outdir=out,
                                evaluator_factory=factory, config_key="k2", **kw)

    ref = go(tmp_path / "ref")
    out = tmp_path / "killed"
    script = f"""
import sys, time
sys.path.insert(0, "tests")
import test_optimize
from test_optimize import HammingEvaluator
from mpi4py import MPI
from pncdolfinx.optimize.run import Optimization, run_optimization
from pncdolfinx.params import DeviceConfig
opt = Optimization(N=8, generations=4, refine_generations=8, population=10, seed=5)
run_optimization(DeviceConfig(), opt, comm=MPI.COMM_WORLD, outdir={str(out)!r},
                 evaluator_factory=lambda c, o, g, N: HammingEvaluator(N, 0.02),
                 config_key="k2")
"""
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    ckpt = out / "checkpoint.json"
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        try:
            state = json.loads(ckpt.read_text())
            if state["content"]["extra"]["stage"] == 1 and state["generation"] >= 3:
                break
        except (OSError, json.JSONDecodeError, KeyError):
            pass
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()[-2000:]
    state = json.loads(ckpt.read_text())
    assert state["content"]["extra"]["stage"] == 1 and state["generation"] < 8
    resumed = go(out, resume=True)
    assert resumed.history == ref.history
    assert np.array_equal(resumed.best_design, ref.best_design)


@pytest.mark.slow
def test_kill_during_the_final_spectra_then_resume_is_exact(tmp_path, mesh_cache):
    """kill -9 in each final sweep of ``pnc optimize``; two --resume runs give the same.

    The first kill comes in the sweep on the optimizer's model, the second in the sweep of
    the remeshed device.
    """
    import signal
    import time

    cfg = tmp_path / "o.toml"
    cfg.write_text(tiny_optimize_toml(6, """W = 0.5958
N = 6
generations = 2
refine_generations = 0
population = 6
seed = 3
"""))

    def cmd(out, *extra):
        return [sys.executable, "-m", "pncdolfinx.cli", "optimize", str(cfg), "-o", str(out),
                "--cache", str(mesh_cache), *extra]

    def run_until(out, points, *extra):
        proc = subprocess.Popen(cmd(out, *extra), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE)
        deadline = time.time() + 900
        while time.time() < deadline and proc.poll() is None:
            if points.exists() and len(points.read_bytes().splitlines()) >= 4:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()[-2000:]

    ref = tmp_path / "ref"
    subprocess.run(cmd(ref), check=True, capture_output=True, timeout=900)
    out = tmp_path / "killed"
    run_until(out, out / "points.jsonl")
    run_until(out, out / "remeshed" / "points.jsonl", "--resume")
    assert not (out / "remeshed" / "spectrum.json").exists()  # really killed in that sweep
    subprocess.run(cmd(out, "--resume"), check=True, capture_output=True, timeout=900)
    for name in ("spectrum.json", "remeshed/spectrum.json"):
        a, b = (json.loads((d / name).read_text()) for d in (ref, out))
        assert np.array_equal(a["W"], b["W"]) and np.allclose(a["T"], b["T"], rtol=1e-12)


@pytest.mark.parametrize("damage", ["wrong number", "truncated"])
def test_a_damaged_adjoint_checkpoint_is_refused(tmp_path, damage):
    from mpi4py import MPI

    from pncdolfinx.config import load_config
    from pncdolfinx.optimize.adjoint import _save, run_adjoint
    from pncdolfinx.optimize.checkpoint import CheckpointError
    from pncdolfinx.optimize.run import Optimization

    ckpt = tmp_path / "adjoint.npz"
    _save(ckpt, np.full(21, 0.5), 1, 3, [{"iteration": 1, "J": 0.5}], "k",
          {"design": None, "J": np.inf, "iteration": 0})
    if damage == "wrong number":
        with np.load(ckpt) as z:
            arrays = dict(z)
        arrays["x"][4] = 0.25  # valid file, wrong content
        np.savez(ckpt, **arrays)
    else:
        ckpt.write_bytes(ckpt.read_bytes()[:200])
    opt = Optimization(N=6, method="adjoint", W=0.5958)
    with pytest.raises(CheckpointError, match=r"adjoint\.npz is (corrupted|unreadable).*delete"):
        run_adjoint(load_config(SMALL), opt, comm=MPI.COMM_WORLD, outdir=tmp_path,
                    resume=True, config_key="k")
    assert not list(tmp_path.glob("*.tmp.npz"))


@pytest.mark.parametrize("command", ["spectrum", "mode", "optimize"])
def test_an_out_of_core_folder_that_cannot_be_written_is_one_line(tmp_path, capsys, command):
    """Refused before any meshing or solving, naming the folder."""
    blocker = tmp_path / "plain"
    blocker.write_text("x")
    assert main([command, str(SMALL), "-o", str(tmp_path / "o"), "--cache",
                 str(tmp_path / "c"), "--out-of-core", str(blocker / "ooc")]) == 2
    err = capsys.readouterr().err
    assert f"out-of-core folder {blocker / 'ooc'}: cannot write" in err, err
    assert "Traceback" not in err and not (tmp_path / "c").exists()
