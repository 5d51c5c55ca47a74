"""Checkpoints of a GA run and the append-only evaluation log.

A checkpoint is one JSON file holding the complete :meth:`GeneticAlgorithm.state
<pncdolfinx.optimize.ga.GeneticAlgorithm.state>` (population, fitnesses, history,
generation and the PCG64 bit-generator state), a caller-defined ``extra`` dict and a
``config_key`` identifying the run configuration. It is written atomically (temporary file
in the same folder, fsync, ``os.replace``), so a run killed at any moment leaves either the
previous or the new checkpoint, never a partial one; a SHA-256 of the content detects
files damaged afterwards. Resuming from it continues the run bit for bit.

The evaluation log is a JSON-lines file with one line per finished evaluation (design key,
fitness, diagnostics and a checksum of the three), fsynced line by line: a killed run loses
at most the evaluations that were in flight. A truncated last line (the process died
mid-write) is ignored on load and cut off before the next append. The log is a cache: a
damaged line (not JSON, or not matching its checksum) is left out and reported in
:attr:`EvaluationLog.damaged`, and its design is evaluated again.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from pncdolfinx.atomic import write_json, write_npz
from pncdolfinx.optimize.ga import GeneticAlgorithm, _float_from_json, _float_to_json

__all__ = [
    "CHECKPOINT_FORMAT",
    "CheckpointError",
    "EvaluationLog",
    "design_key",
    "load_checkpoint",
    "resume",
    "save_checkpoint",
]

#: Format tag of checkpoint files.
CHECKPOINT_FORMAT = "pncdolfinx.checkpoint/1"


class CheckpointError(ValueError):
    """A checkpoint or evaluation log cannot be used (corrupted, or another configuration)."""


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def save_checkpoint(path, ga: GeneticAlgorithm, config_key: str, extra: dict | None = None):
    """Write the GA state atomically to ``path``.

    Args:
        path: checkpoint file (its folder must exist).
        ga: the GA to save (usually right after a ``tell``).
        config_key: identifies the run configuration (e.g. a hash of the config file); a
            resume with another key is refused.
        extra: JSON-serializable data of the caller (e.g. the stage, the best design).

    Returns:
        The path as a :class:`pathlib.Path`.

    Raises:
        TypeError/ValueError: when ``extra`` is not JSON-serializable (nothing is written).
    """
    path = Path(path)
    if not isinstance(config_key, str):
        raise TypeError(f"config_key must be a string, got {type(config_key).__name__}")
    content = {"ga": ga.state(), "extra": {} if extra is None else extra}
    body = _canonical(content)  # raises before anything touches the disk
    payload = {
        "format": CHECKPOINT_FORMAT,
        "config_key": config_key,
        "generation": int(ga.generation),
        "sha256": hashlib.sha256(body.encode()).hexdigest(),
        "content": content,
    }
    return write_json(path, payload, indent=None, durable=True, sort_keys=True,
                      allow_nan=False)


def load_checkpoint(path, config_key: str) -> dict[str, Any]:
    """Read and verify a checkpoint.

    Args:
        path: checkpoint file.
        config_key: the key of the current configuration; must equal the saved one.

    Returns:
        A dict with ``"config_key"``, ``"generation"``, ``"ga"`` (the GA state, for
        :meth:`GeneticAlgorithm.from_state`) and ``"extra"``.

    Raises:
        FileNotFoundError: when the file does not exist.
        CheckpointError: when it is corrupted (truncated, not JSON, bad checksum, malformed
            GA state) or was written for another configuration key.
    """
    path = Path(path)

    def corrupted(why: str) -> CheckpointError:
        return CheckpointError(f"checkpoint {path} is corrupted: {why}. Delete it and run "
                               "again without --resume: the run restarts from its seed and "
                               "reuses the finished evaluations of its logs")

    raw = path.read_bytes()
    try:
        payload = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise corrupted(f"not valid JSON ({exc}); the file may be truncated") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise corrupted(f"not a {CHECKPOINT_FORMAT} file")
    try:
        content, digest, saved_key = payload["content"], payload["sha256"], payload["config_key"]
        body = _canonical(content)
    except (KeyError, TypeError, ValueError) as exc:
        raise corrupted(f"missing or invalid entry {exc}") from None
    if hashlib.sha256(body.encode()).hexdigest() != digest:
        raise corrupted("the content does not match its SHA-256 checksum")
    if saved_key != config_key:
        raise CheckpointError(
            f"checkpoint {path} was written for a different configuration (key {saved_key!r}, "
            f"current {config_key!r}), refusing to resume; use a new output folder or delete it"
        )
    if not isinstance(content, dict) or "ga" not in content or "extra" not in content:
        raise corrupted("missing 'ga' or 'extra'")
    try:
        GeneticAlgorithm.from_state(content["ga"])
    except ValueError as exc:
        raise corrupted(str(exc)) from None
    return {
        "config_key": saved_key,
        "generation": int(content["ga"]["generation"]),
        "ga": content["ga"],
        "extra": content["extra"],
    }


def resume(path, config_key: str, key=None) -> tuple[GeneticAlgorithm, dict]:
    """Load a checkpoint and rebuild the GA (``key``: its design key): ``(ga, extra)``."""
    state = load_checkpoint(path, config_key)
    return GeneticAlgorithm.from_state(state["ga"], key=key), state["extra"]


def arrays_digest(arrays: dict, names) -> str:
    """SHA-256 of the named arrays (name, dtype, shape and bytes of each, in ``names`` order)."""
    h = hashlib.sha256()
    for name in names:
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode() + str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def save_npz_checked(path: Path, arrays: dict, names) -> None:
    """Write ``arrays`` to ``path`` with their digest, atomically (a per-process name, renamed)."""
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    write_npz(path, sha256=arrays_digest(arrays, names), **arrays)


def design_key(array) -> str:
    """Short, exact string key of a 0/1 design or gene vector (for the evaluation cache).

    A design gives ``"d<rows>x<cols>:<hex>"``, a gene vector ``"g<n>:<hex>"``, the hex being
    the bit-packed pixels; equal arrays give equal keys and different ones different keys.
    """
    a = np.asarray(array)
    if a.ndim not in (1, 2) or not np.isin(a, (0, 1)).all():
        raise ValueError("design_key needs a 0/1 vector (genes) or 2-D array (design)")
    head = f"g{a.size}" if a.ndim == 1 else f"d{a.shape[0]}x{a.shape[1]}"
    return f"{head}:{np.packbits(a.astype(np.uint8).ravel()).tobytes().hex()}"


def _line_digest(key, fitness, diagnostics) -> str:
    # diagnostics may hold NaN (an undefined Q): JSON's NaN token, as the line itself has
    body = json.dumps({"key": key, "fitness": fitness, "diagnostics": diagnostics},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(body.encode()).hexdigest()[:16]


class EvaluationLog:
    """Append-only JSON-lines log of finished evaluations (a persistent fitness cache).

    Each line is ``{"key": ..., "fitness": ..., "diagnostics": ..., "sha256": ...}``; a
    later line for the same key wins. Opening the log cuts off a truncated last line left
    by a killed process.

    Args:
        path: the log file (created on the first append; its folder is created).

    Attributes:
        damaged: line numbers (1-based) that the last :meth:`load` left out because they
            were damaged (a truncated last line is not counted: a kill leaves one).
    """

    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.damaged: list[int] = []
        self._repair_tail()

    def _repair_tail(self) -> None:
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            keep = data.rfind(b"\n") + 1  # 0 when the only line is partial
            with open(self.path, "r+b") as fh:
                fh.truncate(keep)
                fh.flush()
                os.fsync(fh.fileno())

    def append(self, key: str, fitness: float, diagnostics: dict | None = None) -> None:
        """Record one finished evaluation (written and fsynced before returning)."""
        if not isinstance(key, str) or not key:
            raise ValueError("an evaluation key must be a non-empty string")
        fit = _float_to_json(fitness)
        line = json.dumps({"key": key, "fitness": fit, "diagnostics": diagnostics,
                           "sha256": _line_digest(key, fit, diagnostics)}, sort_keys=True)
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(line + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def load(self) -> dict[str, dict[str, Any]]:
        """The cache ``key -> {"fitness": float, "diagnostics": ...}``.

        A truncated last line (a killed write) is skipped; any other damaged line (not
        JSON, missing entries, or content that does not match its checksum) is skipped
        and its number recorded in :attr:`damaged`.
        """
        self.damaged = []
        if not self.path.exists():
            return {}
        lines = self.path.read_bytes().split(b"\n")
        complete = lines[-1] == b""  # the file ends with a newline
        if complete:
            lines = lines[:-1]
        cache: dict[str, dict[str, Any]] = {}
        for k, raw in enumerate(lines):
            last = k == len(lines) - 1
            try:
                rec = json.loads(raw.decode("utf-8"))
                key, fit = rec["key"], _float_from_json(rec["fitness"])
                if not isinstance(key, str):
                    raise TypeError("key is not a string")
                digest = rec.get("sha256")  # absent in logs of earlier versions
                if digest is not None and digest != _line_digest(key, rec["fitness"],
                                                                  rec.get("diagnostics")):
                    raise ValueError("checksum mismatch")
            except (UnicodeDecodeError, ValueError, KeyError, TypeError, AttributeError):
                if not (last and not complete):  # not the line a kill cut short
                    self.damaged.append(k + 1)
                continue
            cache[key] = {"fitness": fit, "diagnostics": rec.get("diagnostics")}
        return cache

    def __len__(self) -> int:
        return len(self.load())
