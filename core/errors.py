"""Error types and validation helpers shared by every layer.

Every bad input raises an error that names the field, the value that was expected and the
value that was received (docs/bad-input.md lists them).  Solver failures are *not* errors: they are
statuses, and the caller picks the fallback.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class DFMPCError(Exception):
    """Base class of every error raised by dfmpc.

    Errors pickle and copy with their message (``args``) and every attribute, whatever the
    signature of ``__init__``: errors raised in worker processes (``SubprocVecEnv``, process
    pools) reach the parent intact.  The default ``Exception`` pickling calls ``cls(*args)``,
    which fails for ``__init__`` methods that take the fields rather than the message.
    """

    def __reduce__(self) -> tuple[Any, ...]:
        return _restore, (type(self), self.args, dict(self.__dict__))


class ValidationError(DFMPCError, ValueError):
    """A field has a wrong shape, type or value.

    Attributes
    ----------
    field:
        Dotted name of the offending field, for example ``"system.A"``.
    expected:
        Human-readable description of what was expected.
    received:
        What was received (described in the message).
    hint:
        Optional explanation appended to the message in parentheses.
    """

    def __init__(self, field: str, expected: str, received: Any, hint: str = "") -> None:
        self.field = field
        self.expected = expected
        self.received = received
        self.hint = hint
        message = f"{field}: expected {expected}, received {_describe(received)}"
        if hint:
            message += f" ({hint})"
        super().__init__(message)


class ConfigError(ValidationError):
    """A configuration file or mapping is malformed (unknown key, wrong type, ...)."""


class AssumptionError(DFMPCError, ValueError):
    """A scenario violates one of the paper's assumptions (strict construction only)."""

    def __init__(self, assumption: str, detail: str, report: Any = None) -> None:
        self.assumption = assumption
        self.detail = detail
        self.report = report
        super().__init__(f"{assumption} does not hold: {detail}")


class EmptySetError(ValidationError):
    """A set that must be non-empty (a prediction set, the admissible set, ...) is empty."""


def _restore(cls: type[DFMPCError], args: tuple[Any, ...], state: dict[str, Any]) -> DFMPCError:
    """Rebuild an error from its message arguments and attributes (see :meth:`DFMPCError.__reduce__`)."""
    error = cls.__new__(cls, *args)
    error.args = args
    error.__dict__.update(state)
    return error


def _describe(value: Any) -> str:
    if isinstance(value, np.ndarray):
        if value.size <= 6:
            return f"array {np.array2string(value, precision=4)} with shape {value.shape}"
        return f"array with shape {value.shape}"
    text = repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


def as_matrix(value: Any, field: str, shape: tuple[int | None, int | None] | None = None) -> np.ndarray:
    """Convert ``value`` to a finite float64 2-D array and check its shape.

    ``shape`` entries that are ``None`` are not checked.
    """
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValidationError(field, "a numeric matrix", value) from None
    if array.ndim == 1 and shape is not None and shape[1] == 1:
        array = array.reshape(-1, 1)
    if array.ndim != 2:
        raise ValidationError(field, f"a 2-D matrix{_shape_text(shape)}", array, f"got {array.ndim} dimensions")
    if shape is not None:
        for axis, want in enumerate(shape):
            if want is not None and array.shape[axis] != want:
                raise ValidationError(field, f"shape {_shape_text(shape, bare=True)}", array)
    _check_finite(array, field)
    return array


def as_vector(value: Any, field: str, size: int | None = None) -> np.ndarray:
    """Convert ``value`` to a finite float64 1-D array of the given size."""
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValidationError(field, "a numeric vector", value) from None
    if array.ndim == 0:
        array = array.reshape(1)
    if array.ndim == 2 and 1 in array.shape:
        array = array.ravel()
    if array.ndim != 1:
        raise ValidationError(field, "a 1-D vector", array)
    if size is not None and array.shape[0] != size:
        raise ValidationError(field, f"a vector of length {size}", array)
    _check_finite(array, field)
    return array


def _check_finite(array: np.ndarray, field: str) -> None:
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        raise ValidationError(
            field, "finite values (no NaN or inf)", array, f"entry {tuple(int(i) for i in bad)} is {array[tuple(bad)]}"
        )


def _shape_text(shape: tuple[int | None, int | None] | None, bare: bool = False) -> str:
    if shape is None:
        return ""
    text = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
    return text if bare else f" of shape {text}"
