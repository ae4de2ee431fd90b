"""One formatter of the cells of the Markdown tables (``results.md``, ``summary.md``, ``training.md``
and the README's and docs' tables of ``benchmarks/``): what a table shows for a missing value, a flag,
a number, a percentage and an interval is decided here, and each table only says which format it
uses (``spec``, ``percent``, ``missing``)."""

from __future__ import annotations

import math
from fractions import Fraction
from numbers import Real
from typing import Any

#: What a cell shows for a missing value (``None`` or NaN) unless the table says otherwise.
MISSING = "n/a"


def is_missing(value: Any) -> bool:
    """``None`` or a NaN: a cell without a figure."""
    return value is None or (isinstance(value, float) and math.isnan(value))


def cell(
    value: Any,
    spec: str | None = None,
    *,
    percent: bool = False,
    low: float | None = None,
    high: float | None = None,
    missing: str = MISSING,
) -> str:
    """The text of one table cell.

    ``None`` and NaN show ``missing``; a flag ``yes`` or ``no``; a number is formatted with ``spec``
    (a format specification: ``".4f"``), by default a float with 4 significant digits and an integer
    as it is; anything else as its ``str``.  ``percent`` shows ``100 * value`` followed by `` %``; a
    share of counts given as a :class:`~fractions.Fraction` (``Fraction(violations, steps)``) is rounded
    once, as ``100 * violations / steps`` is, where a float share would be rounded twice.
    ``low`` and ``high`` add the interval ``[low, high]`` in the same format (and scale), left out when
    ``low`` is missing: ``cell(0.0123, ".2f", percent=True, low=0.01, high=0.015)`` is
    ``1.23 % [1.00, 1.50]``."""
    if is_missing(value):
        return missing
    if isinstance(value, bool):
        return "yes" if value else "no"
    if not isinstance(value, Real):
        return str(value)
    text = _number(value, spec, percent)
    if percent:
        text += " %"
    if not is_missing(low):
        text += f" [{_number(low, spec, percent)}, {_number(high, spec, percent)}]"
    return text


def _number(value: Any, spec: str | None, percent: bool) -> str:
    if percent:
        value = 100 * value
    if isinstance(value, Fraction):
        value = float(value)
    if spec is None:
        return f"{value:.4g}" if isinstance(value, float) else str(value)
    return format(value, spec)
