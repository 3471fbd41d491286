"""What a result was computed on: the CPU (model and instruction-set flags) and the versions of Python and of the
libraries a result depends on, recorded in the ``metadata`` of every ``results.json`` the project writes (the
evaluation / training report of :func:`agents.evaluate.evaluate` and the suite benchmark's).

Training is bit-reproducible on one CPU type and one software stack only (the vectorised kernels that numpy, numba
and torch choose depend on the instruction set), so a result names both: two runs whose ``cpu.flags_sha256`` and
``versions`` agree are expected to agree bit for bit; others agree statistically.

``cpu``: ``model`` (``model name`` of ``/proc/cpuinfo`` on Linux, else ``Hardware`` / ``Processor`` there, else
:func:`platform.processor`), ``flags`` (the ``flags`` line of ``/proc/cpuinfo``, ``Features`` on ARM, as a sorted list
of distinct names; empty where there is no ``/proc/cpuinfo``), ``flags_sha256`` (the first 16 hex digits of the
SHA-256 of the sorted flags joined by single spaces: a short key to compare machines), ``machine``
(:func:`platform.machine`), ``source`` (where model and flags were read).

``versions``: ``python``, ``vsenvs`` and, for each of numpy, numba, gymnasium, stable_baselines3, sb3_contrib, torch,
pybullet, jax and sbx that is installed (importable), the version its distribution declares (``importlib.metadata``;
the same string as the module's ``__version__``; pybullet has none), without importing it.
"""

from __future__ import annotations

import hashlib
import importlib.util
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["cpu_info", "versions", "provenance", "LIBRARIES"]

#: The libraries whose versions a result records: module name -> distribution name.
LIBRARIES = {"numpy": "numpy", "numba": "numba", "gymnasium": "gymnasium", "stable_baselines3": "stable-baselines3",
             "sb3_contrib": "sb3-contrib", "torch": "torch", "pybullet": "pybullet", "jax": "jax", "sbx": "sbx-rl"}

_CPUINFO = Path("/proc/cpuinfo")


def _fields(text: str) -> dict[str, str]:
    """The ``key: value`` fields of ``/proc/cpuinfo``, the first occurrence of each: those of the first processor,
    and the machine-wide ones (``Hardware``) that ARM kernels print after the last processor."""
    fields: dict[str, str] = {}
    for line in text.splitlines():
        key, colon, value = line.partition(":")
        if colon and key.strip() not in fields:
            fields[key.strip()] = value.strip()
    return fields


def cpu_info(cpuinfo: str | Path = _CPUINFO) -> dict[str, Any]:
    """The CPU's model and flags (module docstring); ``cpuinfo``: the file to read (``/proc/cpuinfo``)."""
    path = Path(cpuinfo)
    fields: dict[str, str] = {}
    if path.is_file():
        try:
            fields = _fields(path.read_text(encoding="utf-8", errors="replace"))
        except OSError:
            fields = {}
    model = fields.get("model name") or fields.get("Hardware") or fields.get("Processor") or ""
    flags = sorted(set((fields.get("flags") or fields.get("Features") or "").split()))
    source = str(path) if fields else "platform.processor()"
    if not model:
        model = platform.processor() or platform.machine()
    return {"model": model, "flags": flags,
            "flags_sha256": hashlib.sha256(" ".join(flags).encode()).hexdigest()[:16],
            "machine": platform.machine(), "source": source}


def versions() -> dict[str, str]:
    """Versions of Python, vsenvs and the installed libraries of :data:`LIBRARIES` (module docstring)."""
    import vsenvs

    out = {"python": platform.python_version(), "vsenvs": str(getattr(vsenvs, "__version__", "unknown"))}
    for module, dist in LIBRARIES.items():
        if importlib.util.find_spec(module) is None:
            continue
        try:
            out[module] = metadata.version(dist)
        except metadata.PackageNotFoundError:  # a module without distribution metadata: ask the module
            out[module] = str(getattr(__import__(module), "__version__", "unknown"))
    return out


def provenance() -> dict[str, Any]:
    """``{"cpu": cpu_info(), "versions": versions()}``: the machine and software fields of a result's metadata."""
    return {"cpu": cpu_info(), "versions": versions()}
