"""The numba kernel cache of the environments: each environment's recorded kernel selection and its compilation in
parallel processes, longest chain of callees first (:func:`warm_up`, :func:`compile_selection`).

``vsenvs compile`` (:mod:`vsenvs.compile`) records the selections and fills the cache from the command line; the
environments call :func:`warm_up` when they are made. This module imports nothing of the environments, so that they
can call it (the kernels are found by name, ``"module:name"``, in the modules already imported).
"""

from __future__ import annotations

import base64
import importlib
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from vsenvs.registry import env_spec

__all__ = ["KERNELS_FILE", "WORKERS_VARIABLE", "compile_selection", "compile_workers", "kernel_selection", "warm_up"]

#: The per-environment kernel selection (written by ``vsenvs compile --record``).
KERNELS_FILE: Path = Path(__file__).with_name("kernels.json")
#: Environment variable: the number of processes an environment's warm-up compiles in (unset, 0 or 1: no warm-up).
WORKERS_VARIABLE = "VSENVS_COMPILE_WORKERS"
_MIN_PARALLEL = 4  # fewer missing kernels than this are compiled by the calling process alone
_TIMEOUT = 900.0  # s: a warm-up gives up waiting after this (the kernels left compile on first call)
_warmed: set[str] = set()


# ===================================================================== the kernel selection
def _dispatchers() -> dict[str, object]:
    """Every numba dispatcher defined at module level in an imported ``vsenvs`` module, by ``"module:name"``."""
    from numba.core.dispatcher import Dispatcher

    found = {}
    for name, module in list(sys.modules.items()):
        if module is None or not (name == "vsenvs" or name.startswith("vsenvs.")):
            continue
        for obj in list(vars(module).values()):
            if isinstance(obj, Dispatcher) and obj.py_func.__module__ == name:
                found[f"{name}:{obj.py_func.__qualname__}"] = obj
    return found


def _kernel(key: str):
    """The dispatcher named ``"module:name"`` (its module imported), or None when there is none by that name."""
    from numba.core.dispatcher import Dispatcher

    module, _, name = key.partition(":")
    try:
        d = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        return None
    return d if isinstance(d, Dispatcher) else None


def _type_names() -> dict[str, object]:
    """The names that ``repr`` of a numba type uses (``Array(float64, 2, 'C', False, aligned=True)``)."""
    from numba.core import types

    names = {k: v for k, v in vars(types).items() if not k.startswith("_")}
    names["bool"] = types.boolean
    return names


_PICKLED = "pickle:"


def _parse_type(text: str, names: dict[str, object]):
    """The numba type written by :func:`_type_text`."""
    if text.startswith(_PICKLED):  # written by this package's own recording, read as the package's code is
        return pickle.loads(base64.b64decode(text[len(_PICKLED):]))  # noqa: S301
    return eval(text, {"__builtins__": {}}, names)  # noqa: S307 -- the reprs written by record_selection


def _type_text(t, names: dict[str, object]) -> str:
    """``repr`` of a numba type when it rebuilds it (arrays, scalars, tuples), else its pickle (named tuples)."""
    text = repr(t)
    try:
        if _parse_type(text, names) == t:
            return text
    except Exception:  # noqa: BLE001 -- a repr that is not an expression of numba.core.types
        pass
    return _PICKLED + base64.b64encode(pickle.dumps(t)).decode("ascii")


def kernel_selection(env_id: str, path: Path | str = KERNELS_FILE) -> list[dict]:
    """The recorded kernel selection of ``env_id``'s default configuration: ``[{"kernel", "args", "seconds"}]``
    (empty when none was recorded)."""
    env_spec(env_id)
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return []
    return list(data.get("envs", {}).get(env_id, []))


# ===================================================================== parallel compilation
def compile_workers() -> int:
    """How many processes ``vsenvs compile --kernels`` compiles in: ``$VSENVS_COMPILE_WORKERS`` (``0`` or ``1``:
    only the calling process), else the cores this process may use, at most 4."""
    value = os.environ.get(WORKERS_VARIABLE, "")
    if value.strip():
        try:
            return max(1, int(value))
        except ValueError:
            raise ValueError(f"{WORKERS_VARIABLE} must be an integer, got {value!r}") from None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, 4))


def _is_cached(d, sig) -> bool:
    """Whether numba's on-disk cache holds ``d`` compiled for ``sig`` (reads the index only)."""
    try:
        cache = d._cache
        index = cache._cache_file._load_index()
        return cache._index_key(sig, d.targetctx.codegen()) in index
    except Exception:  # a numba without these internals: say no, the compile then finds it in the cache
        return False


def _tasks(rows: Sequence[dict]) -> list[dict]:
    """The compile tasks of a selection: one per kernel (all its signatures, in one process: numba writes one index
    per kernel), with the kernels it calls among them and a priority (the longest chain of compile seconds from it
    to a kernel nothing calls: the chain that bounds the total time)."""
    by_kernel: dict[str, dict] = {}
    for row in rows:
        task = by_kernel.setdefault(row["kernel"], {"kernel": row["kernel"], "sigs": [], "seconds": 0.0})
        task["sigs"].append(row["args"])
        task["seconds"] += float(row.get("seconds", 0.0))
    for key, task in by_kernel.items():
        d = _kernel(key)
        names = d.py_func.__code__.co_names if d is not None else ()
        glob = d.py_func.__globals__ if d is not None else {}
        callees = {f"{g.py_func.__module__}:{g.py_func.__qualname__}" for n in names
                   if (g := glob.get(n)) is not None and hasattr(g, "py_func")}
        task["calls"] = sorted(c for c in callees if c in by_kernel and c != key)
    callers: dict[str, list[str]] = {k: [] for k in by_kernel}
    for key, task in by_kernel.items():
        for callee in task["calls"]:
            callers[callee].append(key)
    rank: dict[str, float] = {}

    def chain(key: str, seen: tuple[str, ...] = ()) -> float:
        if key not in rank:
            up = [chain(c, seen + (key,)) for c in callers[key] if c not in seen]
            rank[key] = by_kernel[key]["seconds"] + max(up, default=0.0)
        return rank[key]

    for key in by_kernel:
        by_kernel[key]["rank"] = chain(key)
    return sorted(by_kernel.values(), key=lambda t: -t["rank"])


def _claim(folder: Path, i: int) -> bool:
    """Claim task ``i`` by creating ``folder/<i>.claim`` exclusively; False when another process holds it."""
    try:
        os.close(os.open(folder / f"{i}.claim", os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    return True


def _run_tasks(folder: Path, tasks: list[dict], helpers: Sequence[subprocess.Popen] = (),
               parent: int | None = None) -> int:
    """Take part in compiling ``tasks``: claim (an exclusive file in ``folder``) the task of highest priority whose
    callees are compiled, compile it into the cache, mark it done; until every task is done. Returns the number of
    tasks this process compiled. Gives up when the processes holding the tasks left are gone."""
    names = _type_names()
    index = {t["kernel"]: i for i, t in enumerate(tasks)}
    done: set[int] = set()
    compiled = 0
    deadline = time.monotonic() + _TIMEOUT
    while len(done) < len(tasks) and time.monotonic() < deadline:
        done.update(i for i in range(len(tasks)) if i not in done and (folder / f"{i}.done").exists())
        chosen = None
        for i, task in enumerate(tasks):
            if i in done or (folder / f"{i}.claim").exists():
                continue
            if all(index[c] in done for c in task["calls"]):
                if not _claim(folder, i):
                    continue
                chosen = i
                break
        if chosen is None:
            if len(done) == len(tasks):
                break
            if parent is not None and os.getppid() != parent:
                break  # the process that asked is gone
            claimed = [i for i in range(len(tasks)) if i not in done and (folder / f"{i}.claim").exists()]
            if claimed and helpers and all(p.poll() is not None for p in helpers):
                done.update(claimed)  # claimed by helpers that ended: those compile on their first call
                continue
            if not claimed:  # nobody works on a callee (kernels calling each other): take one anyway
                for i in range(len(tasks)):
                    if i not in done:
                        if not _claim(folder, i):
                            break
                        chosen = i
                        break
            if chosen is None:
                time.sleep(0.005)
                continue
        task = tasks[chosen]
        try:
            d = _kernel(task["kernel"])
            if d is not None:
                for sig in task["sigs"]:
                    d.compile(tuple(_parse_type(a, names) for a in sig))
                compiled += 1
        except Exception:  # noqa: BLE001 -- a kernel that fails here compiles (and reports) on its first call
            pass
        (folder / f"{chosen}.done").touch()
        done.add(chosen)
    return compiled


def compile_selection(rows: Sequence[dict], workers: int | None = None) -> dict[str, int]:
    """Compile the kernels of ``rows`` (a :func:`kernel_selection`) that the cache lacks, in ``workers`` processes
    (default :func:`compile_workers`): this one and ``workers - 1`` helpers, each taking the next kernel whose callees
    are compiled, longest chain first. Returns ``{"kernels", "missing", "compiled", "helpers"}``."""
    workers = compile_workers() if workers is None else max(1, int(workers))
    names = _type_names()
    missing = []
    for row in rows:
        d = _kernel(row["kernel"])
        if d is None:
            continue  # a selection older than the code: what it meant compiles on first call
        sig = tuple(_parse_type(a, names) for a in row["args"])
        if tuple(sig) not in d.overloads and not _is_cached(d, sig):
            missing.append(row)
    result = {"kernels": len(rows), "missing": len(missing), "compiled": 0, "helpers": 0}
    if not missing:
        return result
    tasks = _tasks(missing)
    with tempfile.TemporaryDirectory(prefix="vsenvs-compile-") as folder:
        Path(folder, "tasks.json").write_text(json.dumps(tasks))
        helpers: list[subprocess.Popen] = []
        if workers > 1 and len(tasks) >= _MIN_PARALLEL and sys.executable:
            env = dict(os.environ, **{WORKERS_VARIABLE: "1"})
            here = str(Path(__file__).resolve().parent.parent)
            if here not in {str(Path(p).resolve()) for p in sys.path if p}:  # put there at run time: pass it on
                env["PYTHONPATH"] = os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH", "")) if p)
            for _ in range(workers - 1):
                helpers.append(subprocess.Popen(
                    [sys.executable, "-m", "vsenvs.compile", "--worker", folder, "--parent", str(os.getpid())],
                    env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        try:
            result["compiled"] = _run_tasks(Path(folder), tasks, helpers)
        finally:
            for p in helpers:
                try:
                    p.wait(timeout=_TIMEOUT)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        result["helpers"] = len(helpers)
    return result


def warm_up(env_id: str, workers: int | None = None) -> dict[str, int] | None:
    """Compile the kernel selection of ``env_id`` that the cache lacks, in parallel (:func:`compile_selection`),
    once per process and id. The environments call it when made with their default robot; it runs only when
    ``workers`` (default ``$VSENVS_COMPILE_WORKERS``) is 2 or more, and returns ``None`` otherwise or when this
    process did it before.

    It is off by default because it was measured slower here: on 2 cores shared with other work, the first use of
    IBVSReach-v0 took 21 s with 2 processes against 18.5 s without (medians of 3, same run), the helper compiling
    numba's own helpers a second time (16.8 s of CPU against 13.8 s) with no idle core to gain on.
    """
    if workers is None:
        value = os.environ.get(WORKERS_VARIABLE, "").strip()
        workers = compile_workers() if value else 0
    if env_id in _warmed or workers < 2:
        return None
    _warmed.add(env_id)
    return compile_selection(kernel_selection(env_id), workers)
