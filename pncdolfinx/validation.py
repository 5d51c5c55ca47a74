"""Parameter errors and validators: a leaf module that imports nothing of the package.

Every parameter dataclass validates itself in ``__post_init__`` with these helpers, so a
wrong value is reported as ``Class.field = value is invalid: <what is allowed>``.
"""

from __future__ import annotations

import math

__all__ = [
    "ParameterError",
    "check",
    "check_count",
    "check_positive",
    "check_whole_cells",
    "is_finite",
    "is_int",
]


class ParameterError(ValueError):
    """A parameter is out of its allowed range; the message names field, value and range."""


def check(cls: str, name: str, value, ok: bool, allowed: str) -> None:
    """Raise :class:`ParameterError` naming ``cls.name = value`` unless ``ok``."""
    if not ok:
        raise ParameterError(f"{cls}.{name} = {value!r} is invalid: {allowed}")


def is_finite(x) -> bool:
    """True for a finite int or float (not a bool, a list or a string)."""
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def is_int(x) -> bool:
    """True for a whole number (an int, or a float with no fractional part)."""
    return is_finite(x) and abs(x - round(x)) < 1e-9


def check_positive(cls: str, name: str, value) -> None:
    """A finite number > 0."""
    check(cls, name, value, is_finite(value) and value > 0, "must be a finite number > 0")


def check_whole_cells(cls: str, name: str, value, minimum: int = 0) -> None:
    """A length counted in lattice cells: a whole number >= ``minimum``."""
    check(cls, name, value, is_int(value) and value >= minimum,
          f"must be a whole number of lattice cells >= {minimum}")


def check_count(cls: str, name: str, value, minimum: int = 0) -> None:
    """A count (points, solves, bands, ...): an integer >= ``minimum``."""
    check(cls, name, value, is_int(value) and value >= minimum,
          f"must be an integer >= {minimum}")
