"""TOML configuration files -> parameter objects.

A config file has an optional top-level ``device`` key and one table per parameter object::

    device = "drop_filter"          # or "unit_cell", "waveguide_supercell"

    [material]                      # SI units
    rho = 2330.0
    lam = 85.502e9
    mu = 72.835e9

    [lattice]
    a = 0.01                        # m
    r_over_a = 0.45

    [waveguide]                     # lengths in units of a
    w = 0.7
    n_rows = 7
    n_cols = 21

    [cavity]
    N = 30
    H = 2
    design = "solid"                # "solid", "vacuum", "checkerboard", a .npy/.txt file
                                    # (relative to this file) or a list of "0101..." rows,
                                    # the first row at the top of the picture

    [pml]                           # thicknesses in lattice cells
    left = 10
    right = 10

    [resolution]
    h_bulk = 0.1

Device families other than the drop filter add their own table, named as the family
(:data:`pncdolfinx.geometry.devices.FAMILIES`)::

    device = "raising_filter"
    [raising_filter]        # RaisingFilter: D, cavities, spacing, offset, ends, plug_r_over_a

    device = "t_splitter"
    [t_splitter]                    # TSplitter: junction, n_right, cavity, gap, port_offset

    device = "hetero"
    [hetero]                        # Hetero: split, incidence
    [hetero.lattice]                # the right section's lattice (e.g. inclusion = "resonant")
    [hetero.cavity]                 # the right section's cavity (N, H, column, design)

Unknown tables and keys are refused with a message listing the valid ones; values are
validated by the dataclasses (:mod:`pncdolfinx.params`).
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np

from pncdolfinx.geometry.design import checkerboard
from pncdolfinx.geometry.devices import FAMILIES
from pncdolfinx.optimize.run import Optimization
from pncdolfinx.params import (
    PML,
    Bands,
    Cavity,
    DeviceConfig,
    Lattice,
    Material,
    ModeSearch,
    ParameterError,
    Ports,
    Resolution,
    Sweep,
    Waveguide,
)

__all__ = ["SECTIONS", "ConfigError", "config_from_dict", "load_config", "parse_design"]

#: Table name -> parameter class.
SECTIONS = {
    "material": Material,
    "lattice": Lattice,
    "waveguide": Waveguide,
    "cavity": Cavity,
    "ports": Ports,
    "pml": PML,
    "resolution": Resolution,
}
#: Tables of what a command computes (not part of the device).
STUDIES = {"bands": Bands, "spectrum": Sweep, "mode": ModeSearch,
           "optimize": Optimization}
_TOP_KEYS = ("device",)


class ConfigError(ParameterError):
    """A configuration file is malformed; the message names the file, table and key."""


def _checked_design(d: np.ndarray, path: Path) -> np.ndarray:
    """A loaded design array, checked before any cast: 2D, square, every entry 0 or 1."""
    if d.dtype.kind not in "biuf" or d.ndim != 2 or d.shape[0] != d.shape[1]:
        raise ConfigError(f"[cavity] design file {path}: expected a square 2D array of 0/1, "
                          f"got dtype {d.dtype} and shape {d.shape}")
    if not np.isin(d, (0, 1)).all():
        bad = d[~np.isin(d, (0, 1))].ravel()[:3]
        raise ConfigError(f"[cavity] design file {path}: entries must be 0 (vacuum) or 1 "
                          f"(solid), found {', '.join(f'{v:g}' for v in bad)}")
    return d.astype(np.int8)


def parse_design(value, N: int, base_dir: Path | None = None) -> np.ndarray:
    """Turn the ``design`` entry of a ``[cavity]`` table into an N x N 0/1 array.

    Args:
        value: ``"solid"``, ``"vacuum"``, ``"checkerboard"``, a file name (``.npy``, or a
            text file of 0/1 rows, top row first), or a list of rows (strings of 0/1 or
            lists of ints), top row first.
        N: pixels per side.
        base_dir: folder that relative file names are taken from.

    Returns:
        The design, row 0 at the bottom.
    """
    if isinstance(value, str):
        key = value.strip().lower()
        if key == "solid":
            return np.ones((N, N), dtype=np.int8)
        if key == "vacuum":
            return np.zeros((N, N), dtype=np.int8)
        if key == "checkerboard":
            return checkerboard(N)
        path = Path(value)
        if base_dir is not None and not path.is_absolute():
            path = base_dir / path
        if not path.exists():
            raise ConfigError(f"[cavity] design = {value!r}: neither 'solid', 'vacuum', "
                              f"'checkerboard' nor an existing file ({path})")
        if not path.is_file():
            raise ConfigError(f"[cavity] design = {value!r}: {path} is not a file")
        if path.suffix == ".npy":
            try:
                d = np.load(path, allow_pickle=False)  # stored with row 0 at the bottom
            except (OSError, ValueError, EOFError) as e:
                raise ConfigError(f"[cavity] design file {path} is not a readable .npy "
                                  f"array ({e})") from e
            return _checked_design(d, path)
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise ConfigError(f"[cavity] design file {path} is not a text file of 0/1 rows "
                              f"({e})") from e
        rows = [ln.split() if " " in ln.strip() else list(ln.strip())
                for ln in text.splitlines() if ln.strip()]
        value = rows
    if isinstance(value, list):
        try:
            rows = [[int(ch) for ch in (r if not isinstance(r, str) else r.strip())]
                    for r in value]
            d = np.array(rows, dtype=np.int8)
        except (TypeError, ValueError) as e:
            raise ConfigError(f"[cavity] design rows must be strings or lists of 0/1: {e}") from e
        return d[::-1].copy()  # written top row first, stored bottom row first
    raise ConfigError(f"[cavity] design has unsupported type {type(value).__name__}")


def _build(section: str, cls, table, source: str, base_dir: Path | None):
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: [{section}] must be a table, got {table!r}")
    valid = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(table) - set(valid))
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {', '.join(map(repr, unknown))} in "
                          f"[{section}]; valid keys: {', '.join(valid)}")
    kwargs = dict(table)
    for f in dataclasses.fields(cls):  # sub-tables, e.g. [hetero.lattice]
        sub = SECTIONS.get(f.name)
        if sub is not None and f.name in kwargs and f.default_factory is sub:
            kwargs[f.name] = _build(f"{section}.{f.name}", sub, kwargs[f.name], source,
                                    base_dir)
    if cls is Cavity and "design" in kwargs:
        kwargs["design"] = parse_design(kwargs["design"], int(kwargs.get("N", Cavity.N)),
                                        base_dir)
    try:
        return cls(**kwargs)
    except ParameterError as e:
        raise ConfigError(f"{source}: [{section}] {e}") from e
    except TypeError as e:
        raise ConfigError(f"{source}: [{section}] {e}") from e


def _family_tables() -> dict[str, str]:
    return {f.table: f.name for f in FAMILIES.values() if f.table}


def _check_tables(data: dict, source: str) -> None:
    tables = _family_tables()
    unknown = sorted(set(data) - set(SECTIONS) - set(STUDIES) - set(_TOP_KEYS) - set(tables))
    if unknown:
        raise ConfigError(f"{source}: unknown table(s) or key(s) {', '.join(map(repr, unknown))};"
                          f" valid tables: {', '.join([*SECTIONS, *STUDIES, *tables])}; valid "
                          f"top-level keys: {', '.join(_TOP_KEYS)}")
    device = data.get("device", "drop_filter")
    if not isinstance(device, str) or device not in FAMILIES:
        raise ConfigError(f"{source}: device = {device!r} is not a device family; known: "
                          f"{', '.join(FAMILIES)}")
    for table, family in tables.items():
        if table in data and family != device:
            raise ConfigError(f"{source}: table [{table}] belongs to device = {family!r}, but "
                              f"device = {device!r}")


def config_from_dict(data: dict, *, source: str = "<dict>",
                     base_dir: Path | None = None) -> DeviceConfig:
    """Build a :class:`DeviceConfig` from a parsed TOML document.

    Args:
        data: the document.
        source: name used in error messages (the file name).
        base_dir: folder for relative file names in the document.
    """
    _check_tables(data, source)
    parts = {name: _build(name, cls, data[name], source, base_dir)
             for name, cls in SECTIONS.items() if name in data}
    device = data.get("device", "drop_filter")
    fam = FAMILIES[device]
    if fam.options is not None:
        parts["options"] = _build(fam.table, fam.options, data.get(fam.table, {}), source,
                                  base_dir)
    try:
        return DeviceConfig(device=device, **parts)
    except ParameterError as e:
        raise ConfigError(f"{source}: {e}") from e


def _read(path: str | Path) -> tuple[dict, Path]:
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"config file {path} does not exist")
    try:
        return tomllib.loads(path.read_text()), path
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from e


def load_config(path: str | Path) -> DeviceConfig:
    """Read a TOML config file into a :class:`DeviceConfig` (see the module docstring)."""
    data, path = _read(path)
    return config_from_dict(data, source=str(path), base_dir=path.parent)


def load_study(path: str | Path, name: str):
    """The study table ``name`` of a config file (e.g. ``[bands]``), defaults if absent."""
    data, path = _read(path)
    _check_tables(data, str(path))
    return _build(name, STUDIES[name], data.get(name, {}), str(path), path.parent)
