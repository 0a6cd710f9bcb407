"""Config validation helpers: every bad value names its field and the allowed range.

A researcher who types ``eps=-0.05`` or ``scenario="dynamc"`` should get one line saying which
field is wrong and what it may be, at construction time, not a traceback from inside jit.
"""

from __future__ import annotations

import difflib
import math
from typing import Any, Iterable, Sequence


class ConfigError(ValueError):
    """A configuration value is outside what the field allows."""


def choice(field: str, value: Any, allowed: Sequence[str]) -> str:
    if value not in allowed:
        close = difflib.get_close_matches(str(value), list(allowed), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"{field}={value!r} is not one of {', '.join(map(repr, allowed))}{hint}")
    return value


def number(
    field: str,
    value: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    integer: bool = False,
) -> None:
    """Check that ``value`` is a finite number in [lo, hi] (open ends where asked)."""
    kind = "an integer" if integer else "a number"
    ok_type = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok_type or (not integer and not math.isfinite(value)):
        raise ConfigError(f"{field}={value!r} must be {kind}{_range(lo, hi, lo_open, hi_open)}")
    bad_lo = lo is not None and (value <= lo if lo_open else value < lo)
    bad_hi = hi is not None and (value >= hi if hi_open else value > hi)
    if bad_lo or bad_hi:
        raise ConfigError(f"{field}={value!r} is out of range: allowed{_range(lo, hi, lo_open, hi_open)}")


def box(field: str, lo: Iterable[float], hi: Iterable[float], size: int = 3) -> None:
    """Check that (lo, hi) is an axis-aligned box: ``size`` finite numbers each, lo < hi."""
    lo, hi = tuple(lo), tuple(hi)
    if len(lo) != size or len(hi) != size:
        raise ConfigError(f"{field} must be two sequences of {size} numbers (low, high); got {lo}, {hi}")
    for i, (a, b) in enumerate(zip(lo, hi)):
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (a, b)) or not a < b:
            raise ConfigError(f"{field} is not a box: axis {i} has low={a!r}, high={b!r}; need finite low < high")


def _range(lo, hi, lo_open, hi_open) -> str:
    if lo is None and hi is None:
        return ""
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    return f" in {left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"
