"""Argument checks shared by the whole package: every public function validates its input through these.

Each check raises ``ValueError`` whose message names the argument, what was expected and what was given.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from numbers import Integral

import numpy as np

__all__ = ["as_array", "check_choice", "check_positive", "check_nonnegative", "check_int", "check_option_keys",
           "check_size", "check_action"]


def as_array(name: str, value: object, shape: Sequence[int | None] | None = None) -> np.ndarray:
    """Return ``value`` as a finite float64 array, checking its shape.

    Args:
        name: argument name used in the error message.
        value: array-like input.
        shape: expected shape; ``None`` entries match any length, a trailing ``...`` is not supported.
            ``None`` for the whole shape accepts any shape.

    Raises:
        ValueError: when ``value`` is not numeric, has the wrong shape, or holds NaN or infinite entries.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {type(value).__name__}") from exc
    if shape is not None and arr.shape != shape:
        ok = arr.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, arr.shape))
        if not ok:
            expected = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "")
            raise ValueError(f"{name} must have shape {expected}), got shape {arr.shape}")
    flat = arr.reshape(-1)
    # x . x is finite exactly when every entry is, unless it overflows: then the element-wise check decides.
    if not math.isfinite(flat @ flat) and not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr.tolist() if arr.size <= 16 else 'an array with NaN/inf'}")
    return arr


def check_choice(name: str, value: object, choices: Iterable[object]) -> object:
    """Check that ``value`` is one of ``choices`` and return it."""
    choices = tuple(choices)
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(repr(c) for c in choices)}; got {value!r}")
    return value


def check_positive(name: str, value: object) -> float:
    """Check that ``value`` is a finite number > 0 and return it as float."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a positive number, got {value!r}") from exc
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def check_nonnegative(name: str, value: object) -> float:
    """Check that ``value`` is a finite number >= 0 and return it as float."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a non-negative number, got {value!r}") from exc
    if not np.isfinite(v) or v < 0.0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


def check_int(name: str, value: object, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """Check that ``value`` is an integer in ``[minimum, maximum]`` (either bound may be ``None``) and return it as int.

    Python and numpy integers are accepted. Floats are refused, even integral-valued ones (``3.0``): a count, an
    index or a seed is counted, not measured, and a float where one is expected is a caller's mistake worth
    reporting (the same rule as :func:`check_size`). Booleans, NaN, strings and every other type are refused too.

    Args:
        name: the argument's name as the user spelled it, used in the message.
        value: the value to check.
        minimum: smallest accepted value, inclusive (``None``: no lower bound).
        maximum: largest accepted value, inclusive (``None``: no upper bound).

    Raises:
        ValueError: ``"{name} must be an integer in [minimum, maximum], got {value!r}"`` (or ``>= minimum``,
            ``<= maximum``, or just ``an integer`` when a bound is absent).
    """
    ok = isinstance(value, Integral) and not isinstance(value, (bool, np.bool_))
    v = int(value) if ok else 0  # type: ignore[call-overload]
    if not ok or (minimum is not None and v < minimum) or (maximum is not None and v > maximum):
        if minimum is not None and maximum is not None:
            expected = f"an integer in [{minimum}, {maximum}]"
        elif minimum is not None:
            expected = f"an integer >= {minimum}"
        elif maximum is not None:
            expected = f"an integer <= {maximum}"
        else:
            expected = "an integer"
        raise ValueError(f"{name} must be {expected}, got {value!r}")
    return v


def check_option_keys(name: str, options: Mapping[str, object], accepted: Iterable[str]) -> None:
    """Check that every key of the mapping ``options`` is one of ``accepted`` (a typo must not pass silently).

    Raises:
        ValueError: naming the unknown keys and listing the accepted ones.
    """
    accepted = tuple(accepted)
    unknown = [key for key in options if key not in accepted]
    if unknown:
        raise ValueError(f"{name} has unknown key(s) {', '.join(map(repr, unknown))}; accepted: "
                         f"{', '.join(map(repr, accepted)) or '(none)'}")


def check_size(name: str, value: object, length: int, minimum: int = 1) -> tuple[int, ...]:
    """Check that ``value`` is a sequence of ``length`` integers, each ``>= minimum``, and return it as a tuple.

    Floats are refused even when integral-valued in appearance (``84.7`` is not a size; ``84.0`` is not either:
    a size is counted, not measured), and so are booleans.

    Raises:
        ValueError: naming the argument, the expected form and the value given.
    """
    try:
        items = tuple(np.asarray(value, dtype=object).reshape(-1))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be {length} integers >= {minimum}, got {value!r}") from exc
    ok = len(items) == length and all(isinstance(v, Integral) and not isinstance(v, bool) for v in items)
    if not ok or min(int(v) for v in items) < minimum:
        raise ValueError(f"{name} must be {length} integers >= {minimum}, got {value!r}")
    return tuple(int(v) for v in items)


def check_action(action: object, size: int, meaning: str, finite: bool = False) -> np.ndarray:
    """``action`` as a float64 array of shape ``(size,)`` (the environments' one action check).

    Args:
        action: the action given to ``step``.
        size: its expected length (6: a camera twist; 2: the commands of a wheeled base).
        meaning: what the entries are, for the message (``"a camera twist (v, w) in [-1, 1]"``).
        finite: also check that every entry is finite (callers that check it in a compiled kernel pass False).

    Raises:
        ValueError: a non-numeric action, the wrong shape, or (with ``finite``) a NaN or infinite entry.
    """
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"action must be a numeric array of shape ({size},), got {type(action).__name__}") from exc
    if a.shape != (size,):
        raise ValueError(f"action must have shape ({size},) ({meaning}), got shape {a.shape}")
    if finite and not all(math.isfinite(v) for v in a.tolist()):
        raise ValueError(f"action must be finite, got {a.tolist()}")
    return a
