"""Atomic writes: a file is either its previous version or the new one, never half of one.

Every result, cache entry and checkpoint pncdolfinx writes goes through here: the content is
written to a temporary file with a unique name in the same folder (two processes writing the
same entry at once do not collide), then renamed over the target with ``os.replace``. If
writing fails (a full disk, an object JSON cannot hold, a kill), the temporary file is removed
and the target is untouched. ``durable=True`` also fsyncs the file and its folder, so the new
version survives a power cut (checkpoints).
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np


def _fsync_dir(folder: Path) -> None:
    # make the rename durable; not possible on every platform / file system
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def file_mode() -> int:
    """The mode ``open()`` gives a new file under the current umask (0o666 & ~umask)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def _replacing(path: Path, suffix: str):
    """A temporary ``(fd, name)`` beside ``path``, renamed over it when the block succeeds.

    The temporary gets the mode ``open()`` would give a new file (mkstemp makes it a private
    0600); if the block fails, it is removed and ``path`` is untouched.
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    try:
        os.fchmod(fd, file_mode())
        yield fd, tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _write(path, fill, *, binary: bool, durable: bool, suffix: str = ".tmp") -> Path:
    path = Path(path)
    with _replacing(path, suffix) as (fd, _):
        with os.fdopen(fd, "wb" if binary else "w", encoding=None if binary else "utf-8") as f:
            fill(f)
            if durable:
                f.flush()
                os.fsync(f.fileno())
    if durable:
        _fsync_dir(path.parent)
    return path


def write_file(path, write, *, suffix: str = ".tmp") -> Path:
    """Write ``path`` atomically with a writer that takes a file name (gmsh, ...).

    ``write(name)`` writes the temporary file ``name`` (ending in ``suffix``, which such
    writers may read the format from); returns the path.
    """
    path = Path(path)
    with _replacing(path, suffix) as (fd, tmp):
        os.close(fd)
        write(tmp)
    return path


def write_text(path, text: str, *, durable: bool = False) -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    return _write(path, lambda f: f.write(text), binary=False, durable=durable)


def write_json(path, obj, *, indent: int | None = 1, durable: bool = False, **dumps) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (serialized before the file is opened).

    ``dumps`` go to :func:`json.dumps` (``sort_keys``, ``allow_nan``, ...).
    """
    return write_text(path, json.dumps(obj, indent=indent, **dumps), durable=durable)


def write_npz(path, *, durable: bool = False, **arrays) -> Path:
    """Write ``arrays`` to the ``.npz`` file ``path`` atomically."""
    return _write(path, lambda f: np.savez(f, **arrays), binary=True, durable=durable,
                  suffix=".tmp.npz")
