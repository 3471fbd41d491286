"""Time the first use of every environment as a pip user meets it, and print a Markdown table.

    python tools/first_use.py [--envs ID ...] [--json PATH] [--keep]

Builds the wheel of this checkout (``pip wheel --no-deps``, from a copy of it), creates a new virtual environment
in a temporary folder outside the repository, installs the wheel there (the core install: no extra, so no torch),
and then, for every registered environment, in its own new process with an empty kernel cache (a new
``NUMBA_CACHE_DIR``), times ``import vsenvs``, ``gym.make(id)``, the first ``reset(seed=0)`` and the first ``step``;
then the same again in a second process that finds the kernels the first one cached. The machine's speed varies
between days, so the same run measures two references beside them: ``python -c "import numpy"`` (median of 5
processes) and Pendulum-v1's ``gym.make`` + first ``reset`` + first ``step`` in a new process.
``docs/first-use.md`` shows a table it printed.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

PROBE = r"""
import json, sys, time
t0 = time.perf_counter()
import gymnasium as gym
import numpy as np
if sys.argv[1].startswith("vsenvs/"):
    import vsenvs
t1 = time.perf_counter()
env = gym.make(sys.argv[1])
t2 = time.perf_counter()
env.reset(seed=0)
t3 = time.perf_counter()
env.action_space.seed(0)
env.step(env.action_space.sample())
t4 = time.perf_counter()
env.close()
print(json.dumps({"import": t1 - t0, "make": t2 - t1, "reset": t3 - t2, "step": t4 - t3}))
"""


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    result = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({result.returncode}):\n{result.stdout}\n{result.stderr}")
    return result


def _clean_env(**extra: str) -> dict[str, str]:
    """The environment of a pip user: nothing of this checkout on the path, no kernel cache set."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR", "VIRTUAL_ENV", "VSENVS_COMPILE_WORKERS")}
    env.update(extra)
    return env


def install(work: Path) -> tuple[Path, float]:
    """Build the wheel, create a venv in ``work`` and install the wheel; return its python and the install time."""
    wheels, source = work / "wheel", work / "source"
    # a copy of the checkout: setuptools writes build/ and *.egg-info next to the sources it builds
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".git", ".venv", "build", "dist", "runs", "site",
                                                                "*.egg-info", "__pycache__", ".*_cache"))
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(wheels), str(source)],
         env=_clean_env())
    (wheel,) = wheels.glob("vsenvs-*.whl")
    _run([sys.executable, "-m", "venv", str(work / "venv")], env=_clean_env())
    python = work / "venv" / "bin" / "python"
    start = time.perf_counter()
    _run([str(python), "-m", "pip", "install", "--quiet", str(wheel)], env=_clean_env(), cwd=work)
    return python, time.perf_counter() - start


def probe(python: Path, env_id: str, cache: Path, cwd: Path, workers: str | None = None) -> dict[str, float]:
    """The seconds of import, make, first reset and first step of ``env_id`` in a new process, its wall time
    (``process``) and the CPU time of it and its children (``cpu``); ``workers`` sets ``VSENVS_COMPILE_WORKERS``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    extra = {"NUMBA_CACHE_DIR": str(cache)} | ({} if workers is None else {"VSENVS_COMPILE_WORKERS": workers})
    result = _run([str(python), "-c", PROBE, env_id], env=_clean_env(**extra), cwd=cwd)
    row = json.loads(result.stdout.strip().splitlines()[-1])
    row["process"] = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the process and the compile helpers it waited for
    row["cpu"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return row


def import_numpy(python: Path, cwd: Path, repeats: int = 5) -> float:
    """Median wall time of ``python -c "import numpy"`` over ``repeats`` new processes, seconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        _run([str(python), "-c", "import numpy"], env=_clean_env(), cwd=cwd)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def table(report: dict) -> str:
    """The Markdown table of a report (seconds)."""
    parallel = report.get("parallel")
    lines = ["| environment | import vsenvs | gym.make | first reset | first step | import + make + reset + step "
             "| CPU time (all processes) | the same, kernels cached |"
             + (f" the same with VSENVS_COMPILE_WORKERS={parallel}: total / CPU |" if parallel else ""),
             "|---|---:|---:|---:|---:|---:|---:|---:|" + ("---:|" if parallel else "")]

    def total(row: dict) -> float:
        return row["import"] + row["make"] + row["reset"] + row["step"]

    for env_id, row in report["envs"].items():
        if "error" in row:
            lines.append(f"| `{env_id}` | fails: `{row['error']}` |" + " |" * (7 if parallel else 6))
            continue
        first = row["first"]
        lines.append(f"| `{env_id}` | {first['import']:.1f} | {first['make']:.1f} | {first['reset']:.1f} "
                     f"| {first['step']:.1f} | **{total(first):.1f}** | {first['cpu']:.1f} "
                     f"| {total(row['cached']):.1f} |"
                     + (f" {total(row['parallel']):.1f} / {row['parallel']['cpu']:.1f} |" if parallel else ""))
    ref = report["references"]
    lines += ["", "| reference (same run) | seconds |", "|---|---:|",
              f"| `python -c \"import numpy\"` (median of 5 processes), before / after the environments | "
              f"{ref['import numpy']:.2f} / {ref['import numpy (after)']:.2f} |",
              f"| Pendulum-v1: import gymnasium + make + first reset + first step | {total(ref['Pendulum-v1']):.2f} |",
              f"| `pip install` of the wheel (core, from the local index) | {report['install']:.1f} |"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", nargs="*", default=None, metavar="ID", help="environment ids (default: all)")
    parser.add_argument("--json", default=None, help="also write the measurements to this JSON file")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder (its path is printed)")
    parser.add_argument("--parallel", type=int, default=None, metavar="N",
                        help="also time each first use with the parallel warm-up in N processes "
                             "(VSENVS_COMPILE_WORKERS=N), in a fresh cache")
    ns = parser.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="vsenvs-first-use-"))
    if work.resolve().is_relative_to(ROOT):
        raise SystemExit(f"the temporary folder {work} is inside the repository: set TMPDIR elsewhere")
    try:
        python, install_seconds = install(work)
        out = json.loads(_run([str(python), "-c", "import json, vsenvs; print(json.dumps(vsenvs.ENV_IDS))"],
                              env=_clean_env(NUMBA_CACHE_DIR=str(work / "unused")), cwd=work).stdout)
        env_ids = ns.envs or out
        unknown = [e for e in env_ids if e not in out]
        if unknown:
            raise SystemExit(f"--envs: unknown ids {unknown}; registered: {', '.join(out)}")
        report: dict = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "install": install_seconds,
                        "cpu_count": os.cpu_count(), "load_average_start": os.getloadavg()[0],
                        "parallel": ns.parallel, "envs": {}}
        report["references"] = {"import numpy": import_numpy(python, work)}
        for env_id in env_ids:
            cache = work / "cache" / env_id.replace("/", "_")
            try:
                first = probe(python, env_id, cache, work)
            except RuntimeError as exc:  # reported in the table, the others still measured
                report["envs"][env_id] = {"error": str(exc).strip().splitlines()[-1]}
                print(f"{env_id:<32} failed: {report['envs'][env_id]['error']}", file=sys.stderr, flush=True)
                continue
            cached = probe(python, env_id, cache, work)
            report["envs"][env_id] = {"first": first, "cached": cached}
            if ns.parallel:
                report["envs"][env_id]["parallel"] = probe(
                    python, env_id, work / "cache" / f"{env_id}-parallel".replace("/", "_"), work,
                    workers=str(ns.parallel))
            print(f"{env_id:<32} first {first['process']:6.1f} s, cached {cached['process']:5.1f} s",
                  file=sys.stderr, flush=True)
        report["references"]["Pendulum-v1"] = probe(python, "Pendulum-v1", work / "cache" / "pendulum", work)
        report["references"]["import numpy (after)"] = import_numpy(python, work)
        report["load_average_end"] = os.getloadavg()[0]
    finally:
        if ns.keep:
            print(f"kept {work}", file=sys.stderr)
        else:
            shutil.rmtree(work, ignore_errors=True)
    if ns.json:
        Path(ns.json).write_text(json.dumps(report, indent=2) + "\n")
    command = "python tools/first_use.py" + (f" --parallel {ns.parallel}" if ns.parallel else "")
    print(f"Measured {report['date']} on {report['cpu_count']} cores (1-minute load average "
          f"{report['load_average_start']:.1f} at the start, {report['load_average_end']:.1f} at the end): "
          f"`{command}`\n")
    print(table(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
