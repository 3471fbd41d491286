"""The benchmark from end to end: :func:`run_benchmark` (plan, run the unfinished tasks, aggregate, write the
report, the folder locked) and :func:`main`, the entry point of ``vsenvs benchmark``."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from agents.benchmark.execute import run_tasks
from agents.benchmark.plan import BenchmarkArgs, build_parser, plan_benchmark
from agents.benchmark.report import _suite_table, write_benchmark_report
from agents.benchmark.statistics import aggregate
from agents.config import run_command
from agents.runlock import folder_lock

__all__ = ["run_benchmark", "main"]


def run_benchmark(args: BenchmarkArgs, command: str | None = None) -> dict[str, Any]:
    """Plan (every check first), run the unfinished tasks, aggregate and write the report; returns results.json's
    content. The benchmark folder is locked while it runs."""
    plan = plan_benchmark(args, command=command)
    with folder_lock(plan.out):
        markers, tasks_run, started = run_tasks(plan, progress=bool(args.progress))
        results = aggregate(plan, markers)
        results["metadata"]["wall_time_s"] = round(time.time() - started, 3)
        results["metadata"]["tasks_run"] = tasks_run
        write_benchmark_report(results, plan.out)
    return results


def _summary(results: Mapping[str, Any]) -> str:
    from agents.report import _md_table

    return _md_table(*_suite_table(results))


def main(argv: Sequence[str] | None = None, prog: str = "vsenvs benchmark") -> int:
    """Entry point of ``vsenvs benchmark``: invalid arguments exit with status 2 before anything runs."""
    done = run_command(BenchmarkArgs, build_parser(prog), run_benchmark, prog, argv)
    if done is None:
        return 130
    _, results, started = done
    print(_summary(results))
    out = Path(results["metadata"]["out"])
    print(f"report: {out / 'report.md'}, {out / 'report.html'}, {out / 'results.json'}")
    print(f"wall time: {time.time() - started:.0f} s")
    return 0
