"""Policy specification strings: ``"name"`` or ``"name:key=value,key=value"``.

Values are parsed without ``eval``: integers, floats, booleans (``true``/``false``), ``none``, parenthesised tuples of
those (``"(4,0.4,30)"``) and otherwise plain strings. Commas inside parentheses do not split arguments. The same
strings are valid YAML scalars, so specs can live in configuration files. :func:`format_spec` is the inverse of
:func:`parse_spec`.
"""

from __future__ import annotations

import re
from typing import Any

__all__ = ["parse_spec", "parse_value", "format_spec"]

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]*$")
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_INT = re.compile(r"^[+-]?\d+$")
_FLOAT = re.compile(r"^[+-]?(\d+\.\d*|\.\d+|\d+)([eE][+-]?\d+)?$|^[+-]?(inf|nan)$", re.IGNORECASE)


def _split_top_level(text: str, spec: str) -> list[str]:
    parts, depth, current = [], 0, []
    for ch in text:
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
            if depth < 0:
                raise ValueError(f"spec has an unbalanced ')': {spec!r}")
        if ch == "," and depth == 0:
            parts.append("".join(current))
            current = []
        else:
            current.append(ch)
    if depth != 0:
        raise ValueError(f"spec has an unbalanced '(': {spec!r}")
    parts.append("".join(current))
    return parts


def parse_value(text: str) -> Any:
    """One value of a spec: int, float, bool, None, a tuple ``(a,b,...)`` of those, or the stripped string."""
    t = text.strip()
    if t.startswith("(") and t.endswith(")"):
        inner = t[1:-1].strip()
        if not inner:
            return ()
        return tuple(parse_value(p) for p in _split_top_level(inner, text) if p.strip() != "")
    low = t.lower()
    if low == "true":
        return True
    if low == "false":
        return False
    if low in ("none", "null"):
        return None
    if _INT.match(t):
        return int(t)
    if _FLOAT.match(t):
        return float(t)
    if "(" in t or ")" in t:
        raise ValueError(f"value {text!r} is not a parenthesised tuple nor a plain string")
    return t


def parse_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """Split ``"ibvs:interaction=mean,gain=(4,0.4,30)"`` into ``("ibvs", {"interaction": "mean", "gain": (4, 0.4,
    30)})``.

    Raises:
        ValueError: an empty or malformed name, an argument without ``=``, a repeated key, unbalanced parentheses.
    """
    if not isinstance(spec, str):
        raise ValueError(f"spec must be a string like 'ibvs:interaction=mean,gain=0.5', got {type(spec).__name__}")
    name, sep, rest = spec.strip().partition(":")
    name = name.strip()
    if not _NAME.match(name):
        raise ValueError(f"spec must start with a policy name (letters, digits, '-', '_'), got {spec!r}")
    kwargs: dict[str, Any] = {}
    if sep and rest.strip():
        for part in _split_top_level(rest, spec):
            key, eq, value = part.partition("=")
            key = key.strip()
            if not eq or not _KEY.match(key):
                raise ValueError(f"spec arguments must be key=value, got {part.strip()!r} in {spec!r}")
            if key in kwargs:
                raise ValueError(f"spec repeats the argument {key!r}: {spec!r}")
            kwargs[key] = parse_value(value)
    return name, kwargs


def _format_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "none"
    if isinstance(value, (tuple, list)):
        return "(" + ",".join(_format_value(v) for v in value) + ")"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def format_spec(name: str, kwargs: dict[str, Any] | None = None) -> str:
    """The spec string of a policy name and its arguments (keys in the given order); inverse of :func:`parse_spec`."""
    if not kwargs:
        return name
    return name + ":" + ",".join(f"{k}={_format_value(v)}" for k, v in kwargs.items())
