"""Validation of user input: one helper for numbers, one for names, one for flags, one for arrays.

Every option, argument and action a user gives goes through these, so that a bad value gets
the same kind of message everywhere (what was wrong, what is allowed) and is a ``ValueError``
(``KeyError`` for an unknown name), never a ``TypeError`` from deep inside numpy.  Python and
NumPy numbers are accepted alike; booleans, strings, complex numbers and containers are not
numbers.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["check_flag", "check_name", "check_real", "check_real_array"]

_REAL_TYPES = (int, float, np.integer, np.floating)


def _interval(low: float, high: float, low_open: bool, high_open: bool) -> str:
    return f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"


def check_real(name: str, value: Any, low: float = -math.inf, high: float = math.inf, *, low_open: bool = False,
               high_open: bool = False, integer: bool = False) -> float:  # fmt: skip
    """``float(value)`` if it is a finite real number in the range, else ``ValueError``.

    Args:
        name: what the value is, for the message (``"fault onset_s"``).
        value: a Python or NumPy real number (not a bool).
        low, high: the allowed range; ``low_open``/``high_open`` exclude the ends.
        integer: also require a whole number.

    Example:
        >>> check_real("health", np.float32(0.5), 0.0, 1.0, low_open=True)
        0.5
    """
    allowed = _interval(low, high, low_open, high_open) + (" (a whole number)" if integer else "")
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, _REAL_TYPES):
        raise ValueError(f"{name} must be a real number in {allowed}, got {value!r} ({type(value).__name__})")
    v = float(value)
    inside = (v > low if low_open else v >= low) and (v < high if high_open else v <= high)
    if not (math.isfinite(v) and inside) or (integer and v != int(v)):
        raise ValueError(f"{name} must be {'finite and ' if not math.isfinite(v) else ''}in {allowed}, got {value!r}")
    return v


def check_name(name: str, value: Any, allowed: Collection[str]) -> str:
    """``value`` if it is one of the ``allowed`` strings, else ``ValueError`` listing them.

    Example:
        >>> check_name("turbulence", "light", ("none", "light"))
        'light'
    """
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}")
    return value


def check_flag(name: str, value: Any) -> bool:
    """``bool(value)`` for a Python or NumPy bool, else ``ValueError`` (no truthy strings)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_real_array(
    name: str, value: Any, shape: Sequence[int] | None = None, copy: bool = True
) -> NDArray[np.float64]:
    """A finite float64 array of real numbers (ints and floats, no bools, strings or complex).

    ``shape`` (if given) must match exactly; ``ValueError`` otherwise.  With ``copy=False`` a
    float64 ``value`` is returned as it is (for a caller that only reads it before returning).
    """
    arr = np.asarray(value) if not isinstance(value, (dict, set, str, bytes)) else np.asarray(None, dtype=object)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must hold real numbers, got {value!r:.120} (dtype {arr.dtype})")
    if shape is not None and arr.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    out = arr.astype(np.float64, copy=copy)
    if not np.isfinite(out).all():
        raise ValueError(f"{name} must be finite, got {value!r:.120}")
    return out
