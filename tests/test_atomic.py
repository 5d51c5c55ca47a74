"""Atomic writes: a failed write leaves the previous file and no temporary behind."""

import json
from pathlib import Path

import numpy as np
import pytest

from pncdolfinx.atomic import write_file, write_json, write_npz, write_text


def _left(folder):
    return sorted(p.name for p in folder.iterdir())


def test_json_round_trip_and_overwrite(tmp_path):
    path = tmp_path / "a.json"
    write_json(path, {"x": 1.5})
    write_json(path, {"x": 2.5, "y": [1, 2]}, durable=True, sort_keys=True)
    assert json.loads(path.read_text()) == {"x": 2.5, "y": [1, 2]}
    assert _left(tmp_path) == ["a.json"]


def test_a_result_gets_the_mode_open_would_give_it(tmp_path):
    import os

    mask = os.umask(0o027)
    try:
        path = write_json(tmp_path / "a.json", {"x": 1})
    finally:
        os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o640  # not mkstemp's private 0600


def test_a_mesh_cache_entry_is_not_private(tmp_path):
    import os

    from conftest import ROOT
    from mpi4py import MPI

    from pncdolfinx.config import load_config
    from pncdolfinx.geometry.devices import device_layout
    from pncdolfinx.meshing import mesh_file

    cfg = load_config(ROOT / "examples" / "small_drop_filter.toml")
    mask = os.umask(0o022)
    try:
        mesh_file(device_layout(cfg), cfg.resolution, MPI.COMM_SELF, cache=tmp_path)
    finally:
        os.umask(mask)
    written = sorted(p for p in tmp_path.iterdir())
    assert [p.suffix for p in written] == [".json", ".msh"]  # no temporary left
    assert all(p.stat().st_mode & 0o777 == 0o644 for p in written)


def test_a_value_json_cannot_hold_leaves_the_previous_file(tmp_path):
    path = tmp_path / "a.json"
    write_json(path, {"x": 1})
    with pytest.raises(TypeError):
        write_json(path, {"x": {1, 2}})  # a set
    with pytest.raises(ValueError):
        write_json(path, {"x": float("nan")}, allow_nan=False)
    assert json.loads(path.read_text()) == {"x": 1}
    assert _left(tmp_path) == ["a.json"]


def test_a_write_that_fails_midway_removes_its_temporary(tmp_path):
    path = tmp_path / "a.npz"
    write_npz(path, u=np.arange(3.0))

    class Unpicklable:
        def __reduce__(self):
            raise RuntimeError("cannot pickle")

    bad = np.empty(1, dtype=object)
    bad[0] = Unpicklable()
    with pytest.raises(RuntimeError, match="cannot pickle"):
        write_npz(path, u=np.arange(5.0), v=bad)  # fails inside np.savez, file half-written
    with np.load(path) as f:
        assert f["u"].tolist() == [0.0, 1.0, 2.0]
    assert _left(tmp_path) == ["a.npz"]


def test_writers_of_one_entry_use_their_own_temporaries(tmp_path, monkeypatch):
    # two writers at once (evaluation groups, ranks): each renames its own complete file
    import pncdolfinx.atomic as atomic

    names = []
    real = atomic.tempfile.mkstemp

    def spy(**kw):
        fd, name = real(**kw)
        names.append(name)
        return fd, name

    monkeypatch.setattr(atomic.tempfile, "mkstemp", spy)
    write_text(tmp_path / "e.txt", "one")
    write_text(tmp_path / "e.txt", "two")
    assert len(set(names)) == 2 and all(n.startswith(str(tmp_path)) for n in names)
    assert (tmp_path / "e.txt").read_text() == "two"


def test_a_writer_by_file_name_that_fails_leaves_the_previous_file(tmp_path):
    path = tmp_path / "m.msh"
    write_file(path, lambda name: Path(name).write_text("old"), suffix=".msh")

    def broken(name):
        assert name.endswith(".msh")  # the writer may read the format from the suffix
        Path(name).write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_file(path, broken, suffix=".msh")
    assert path.read_text() == "old"
    assert _left(tmp_path) == ["m.msh"]
