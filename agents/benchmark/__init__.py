"""The suite benchmark: environment x algorithm x seed trials against every environment's analytic baselines.

```
vsenvs benchmark --envs vsenvs/PointDepth-v0,vsenvs/SphereRadius-v0 --algos ppo,ppo+active-sfm --seeds 0,1,2 \\
    --workers 2 --out runs/suite
vsenvs benchmark --config benchmarks/suite.yml --workers 2 --out runs/suite --resume   # the default suite
vsenvs benchmark ... --address 10.0.0.1:6379                                            # on a Ray cluster
```

The run, in one direction, one module per stage; each imports only the stages before it:

1. :mod:`agents.benchmark.plan`: the arguments, the ``--config`` file, the seeds and the grid of trials;
   :func:`plan_benchmark` checks everything before any training and before anything is written;
2. :mod:`agents.benchmark.execute`: the tasks (trials and baseline evaluations) serially in this process with
   ``--workers 1``, else as Ray tasks of one CPU each; their completion markers, ``--resume``, the progress;
3. :mod:`agents.benchmark.statistics`: the normalised scores and rliable's intervals, :func:`aggregate` (the
   content of results.json);
4. :mod:`agents.benchmark.report`: the suite table, the Markdown / HTML reports and figures,
   :func:`write_benchmark_report`;
5. :mod:`agents.benchmark.run`: :func:`run_benchmark` (the four stages, the folder locked) and :func:`main`.

Output (written atomically, SIGINT held off while the files are swapped in): ``DIR/results.json`` (``trials``,
``aggregates``, ``suite``, ``baselines``, ``performance_profile``, ``metadata``), ``DIR/report.md``,
``DIR/report.html`` (figures embedded) and ``DIR/figures/*.png``; each trial's and each baseline evaluation's
folder under ``DIR/trials/`` and ``DIR/baselines/``.
"""

from __future__ import annotations

from agents.benchmark.execute import curve_checkpoints, run_baselines, run_tasks, run_trial
from agents.benchmark.plan import (
    BASELINE_MARKER,
    BENCHMARK_SCHEMA,
    TRIAL_MARKER,
    TRIAL_SETTINGS,
    BenchmarkArgs,
    BenchmarkPlan,
    Trial,
    build_parser,
    check_address,
    parse_list,
    parse_seeds,
    plan_benchmark,
)
from agents.benchmark.report import (
    REPORT_FILES,
    render_benchmark_html,
    render_benchmark_markdown,
    suite_table,
    write_benchmark_report,
)
from agents.benchmark.run import main, run_benchmark
from agents.benchmark.statistics import (
    BOOTSTRAP_REPS,
    RETURN_MARGIN,
    _iqm_interval,
    aggregate,
    normalized_score,
    return_score_rule,
    success_score,
    with_success_scores,
)

__all__ = [
    "suite_table",
    "BENCHMARK_SCHEMA",
    "TRIAL_MARKER",
    "BASELINE_MARKER",
    "TRIAL_SETTINGS",
    "BOOTSTRAP_REPS",
    "REPORT_FILES",
    "BenchmarkArgs",
    "Trial",
    "BenchmarkPlan",
    "parse_seeds",
    "parse_list",
    "check_address",
    "plan_benchmark",
    "run_trial",
    "run_baselines",
    "run_tasks",
    "curve_checkpoints",
    "normalized_score",
    "RETURN_MARGIN",
    "return_score_rule",
    "success_score",
    "with_success_scores",
    "aggregate",
    "render_benchmark_markdown",
    "render_benchmark_html",
    "write_benchmark_report",
    "run_benchmark",
    "build_parser",
    "main",
    "_iqm_interval",
]
