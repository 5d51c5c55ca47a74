"""Device families: registered layout builders, each with its own TOML table.

A family turns a :class:`~pncdolfinx.params.DeviceConfig` into a
:class:`~pncdolfinx.geometry.layouts.Layout`. Its reference model is derived from the
device (every design cell restored to a normal lattice cell, :meth:`Layout.reference`),
never built by hand. Transmission is normalized by the power through one port of a
normalization model: the reference by default; a family whose reference is not a straight
guide (the T-splitter) names an incident-power model instead.

::

    from pncdolfinx.geometry.devices import device_layout, reference_layout, FAMILIES
    layout = device_layout(cfg)          # cfg.device names the family
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from pncdolfinx.geometry import families, layouts
from pncdolfinx.params import DeviceConfig, Hetero, RaisingFilter, TSplitter
from pncdolfinx.validation import ParameterError

__all__ = [
    "FAMILIES",
    "Family",
    "device_layout",
    "family_of",
    "normalization_layout",
    "reference_layout",
    "register",
]


@dataclass(frozen=True)
class Family:
    """A registered device family.

    Args:
        name: the value of ``device`` in a config.
        build: ``build(cfg, repair=False) -> Layout``.
        table: its TOML table (``None``: only the shared tables).
        options: the dataclass of that table.
        reference_name: name of the reference layout (default ``<name>_reference``).
        norm_port: port of the normalization model whose power is the incident power.
        incident: ``incident(cfg) -> Layout | None`` of the normalization model when it is
            not the reference (``None``, or a call returning ``None``: the reference).
        description: one line for listings.
    """

    name: str
    build: Callable
    table: str | None = None
    options: type | None = None
    reference_name: str | None = None
    norm_port: str = "out"
    incident: Callable | None = None
    description: str = ""


FAMILIES: dict[str, Family] = {}


def register(family: Family) -> Family:
    """Add a family to :data:`FAMILIES` (its name must be new)."""
    if family.name in FAMILIES:
        raise ValueError(f"device family {family.name!r} is already registered")
    FAMILIES[family.name] = family
    return family


def family_of(cfg_or_name) -> Family:
    """The family of a config (or of a family name)."""
    name = cfg_or_name if isinstance(cfg_or_name, str) else cfg_or_name.device
    if name not in FAMILIES:
        raise ParameterError(f"device = {name!r} is not a device family; known: "
                             f"{', '.join(FAMILIES)}")
    return FAMILIES[name]


def device_layout(cfg: DeviceConfig, *, repair: bool = False) -> layouts.Layout:
    """The layout of the configured device (validates cross-field constraints)."""
    fam = family_of(cfg)
    if fam.options is not None and cfg.options is not None and not isinstance(
            cfg.options, fam.options):
        raise ParameterError(f"device {fam.name!r} takes [{fam.table}] options, got "
                             f"{type(cfg.options).__name__}")
    return fam.build(cfg, repair=repair)


def reference_layout(cfg: DeviceConfig) -> layouts.Layout:
    """The device with every design cell restored to a normal lattice cell."""
    return device_layout(cfg).reference(family_of(cfg).reference_name)


def normalization_layout(cfg: DeviceConfig) -> tuple[layouts.Layout, str]:
    """The model and port whose power normalizes the transmission (the incident power)."""
    fam = family_of(cfg)
    incident = fam.incident(cfg) if fam.incident is not None else None
    if incident is not None:
        return incident, fam.norm_port
    return reference_layout(cfg), fam.norm_port


register(Family("drop_filter", lambda cfg, repair=False: layouts.drop_filter(cfg, repair=repair),
                reference_name="straight_waveguide",
                description="W1 guide and one pixel cavity H rows above it (Figs. 1-14)"))
register(Family("unit_cell", lambda cfg, repair=False: layouts.unit_cell(cfg.lattice),
                description="the lattice's unit cell, periodic (bands)"))
register(Family("waveguide_supercell",
                lambda cfg, repair=False: layouts.waveguide_supercell(cfg.lattice, cfg.waveguide),
                description="one column of the W1 guide, periodic (dispersion)"))
register(Family("raising_filter", families.raising_filter, table="raising_filter",
                options=RaisingFilter, incident=families.raising_filter_incident,
                description="two parallel W1 guides, one or two cavities between (Fig. 16)"))
register(Family("hetero", families.hetero, table="hetero", options=Hetero,
                description="two drop-filter sections with their own lattices in series "
                            "(Fig. 15)"))
register(Family("t_splitter", families.t_splitter, table="t_splitter", options=TSplitter,
                incident=families.t_splitter_incident,
                description="W1 input guide ending on a perpendicular guide (Fig. 17)"))
