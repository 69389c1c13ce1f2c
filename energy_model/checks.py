"""Input checks shared by every package: finite, positive, bounded numbers, and error locations.

Every layer (library, planner, command line, HTTP, scenario files) reports a bad value as
``<location>: <problem>``, with the location written one way: ``edges[3].terrain``,
``vehicle.Kt.farm_track``. :func:`format_location` writes it from a pydantic-style location
tuple and :func:`parse_location` reads it back (the HTTP layer's ``loc`` list).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence

import numpy as np

__all__ = [
    "format_location",
    "parse_location",
    "first_error",
    "finite_number",
    "finite_array",
]

_LOCATION_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def format_location(loc: Iterable, prefix: str = "") -> str:
    """A location tuple as one string: ``("edges", 3, "terrain")`` -> ``"edges[3].terrain"``.

    Parameters
    ----------
    loc : iterable of str or int
        Path of the offending field, as pydantic's ``ValidationError.errors()[i]["loc"]``.
    prefix : str
        Location of the enclosing object (``"vehicle"``), written first.

    Returns
    -------
    str
        Dotted path with list indices in brackets.
    """
    out = prefix
    for part in loc:
        if isinstance(part, int) and not isinstance(part, bool):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def parse_location(field: str | None) -> list[str | int]:
    """The inverse of :func:`format_location`.

    ``"edges[3].terrain"`` -> ``["edges", 3, "terrain"]``.
    """
    if not field:
        return []
    return [name if name else int(index) for name, index in _LOCATION_PART.findall(field)]


def first_error(err, prefix: str = "") -> tuple[str, str]:
    """The location and message of the first problem of a pydantic ``ValidationError``.

    Parameters
    ----------
    err : pydantic.ValidationError
        The validation error.
    prefix : str
        Location of the validated object in its document (``"vehicle"``).

    Returns
    -------
    (str, str)
        ``(location, message)``; the message notes how many more problems there are.
    """
    errors = err.errors()
    first = errors[0]
    location = format_location(first.get("loc", ()), prefix)
    message = str(first.get("msg", "invalid value"))
    if message.startswith("Value error, "):
        message = message[len("Value error, ") :]
    more = len(errors) - 1
    if more:
        message += f" (and {more} more problem{'s' if more > 1 else ''})"
    return location, message


def finite_number(
    name: str,
    value,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    lower: float | None = None,
    upper: float | None = None,
) -> float:
    """``value`` as a finite float, or a ``ValueError`` naming ``name`` and the problem.

    Parameters
    ----------
    name : str
        Field name for the message.
    value : object
        The value to check (a bool is not a number).
    positive, nonnegative : bool
        Require ``> 0`` or ``>= 0``.
    lower, upper : float, optional
        Inclusive bounds.
    """
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and x <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if nonnegative and x < 0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    if lower is not None and x < lower:
        raise ValueError(f"{name} must be at least {lower:g}, got {value!r}")
    if upper is not None and x > upper:
        raise ValueError(f"{name} must be at most {upper:g}, got {value!r}")
    return x


def finite_array(name: str, values, *, ndim: int | None = None, shape: Sequence | None = None):
    """``values`` as a float array with no NaN or infinity, or a ``ValueError`` naming ``name``.

    Parameters
    ----------
    name : str
        Argument name for the message.
    values : array_like
        The values.
    ndim : int, optional
        Required number of dimensions.
    shape : sequence of int, optional
        Required shape.
    """
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of real numbers") from None
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D, got shape {arr.shape}")
    if shape is not None and arr.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr.reshape(-1)))[0])
        raise ValueError(f"{name} contains NaN or infinite values (first at index {bad})")
    return arr
