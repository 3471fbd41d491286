"""The suite benchmark: environment x algorithm x seed trials against every environment's analytic baselines.

```
vsenvs benchmark --envs vsenvs/PointDepth-v0,vsenvs/SphereRadius-v0 --algos ppo,ppo+active-sfm --seeds 0,1,2 \\
    --workers 2 --out runs/suite
vsenvs benchmark --config benchmarks/suite.yml --workers 2 --out runs/suite --resume   # the default suite
vsenvs benchmark ... --address 10.0.0.1:6379                                            # on a Ray cluster
```

The run, in one direction: :func:`plan_benchmark` resolves every trial's configuration with
:func:`agents.train.plan_run` (the registry entry, the hyperparameters of ``agents/hyperparams/<algo>.yml`` under
the env's key, whose ``n_timesteps`` is the training budget unless ``--timesteps`` overrides it, the env kwargs, the
algorithm, the baseline of a residual ``<algo>+<baseline>``) and checks the seeds, the output folder and the Ray
address; anything wrong raises before any training and before anything is written. Then the tasks run (serially in
this process with ``--workers 1``, else as Ray tasks of one CPU each), and :func:`write_benchmark_report` writes the
statistics and the report.

Tasks:

* a **trial** trains through :func:`agents.train.train` (the code of ``train.py``; one torch thread) into its usual
  run folder ``DIR/trials/<env>/<algo>/seed_<s>/``, evaluates the trained policy on the shared evaluation seeds
  ``eval_seed + i`` (``i < episodes``), computes its **evaluation curve** and writes ``trial.json`` last,
  atomically: the completion marker;
* a **baseline evaluation** per environment runs the env's default baselines (:attr:`vsenvs.registry.EnvSpec.baselines`)
  plus ``random`` once on the same seeds (they are deterministic given the seed) into ``DIR/baselines/<env>/``
  (a report folder and the marker ``baselines.json``).

Evaluation curve (``eval_curve: {"steps", "returns"}`` of each trial; the report's learning curves): with
``curve_points`` = P > 0 (``--curve-points``, default 5) the trial's checkpoints are saved every ``timesteps // P``
steps (rounded down to a multiple of ``n_envs`` by CheckpointCallback) and the untrained policy as
``checkpoints/model_0_steps.zip``; the points are step 0, the first P - 1 checkpoints and the final ``model.zip`` at the
trained steps (not the checkpoint at the budget, which is saved inside PPO's last rollout, before its last update).
Each point's model, with its own VecNormalize statistics, is evaluated by :func:`agents.evaluate.evaluate`
(deterministic actions, a fresh environment) on the first ``curve_episodes`` shared seeds (``--curve-episodes``,
default 5 or ``--episodes`` if fewer, at most ``--episodes``), and the point is the mean return: the last point
equals the final evaluation's mean over those episodes. ``--curve-points 0``: no curve, the checkpoints every
``timesteps // 4`` steps as before. ``learning_curve`` keeps the mean training-episode return (stochastic policy,
training seeds, ``train_episodes.csv``) per step bin; it is not plotted.

A trial's results do not depend on where it ran (serial, local Ray with any number of workers, a cluster): same
seeds, one torch thread, CPU. ``--resume`` reruns only the tasks without a marker (a partly written trial folder is
removed and the trial rerun from its start, so the results equal an uninterrupted run's).

Ray (tested with 2.60; ``pip install 'vsenvs[ray]'``): each task is a Ray core task with ``num_cpus=1`` and no
retry; a local instance is started with ``ray.init(num_cpus=workers, include_dashboard=False)`` and shut down at the
end, a cluster is joined with ``ray.init(address=...)`` (a TCP connection to the address is tried first, 3 s). Ray's
usage statistics are off unless ``RAY_USAGE_STATS_ENABLED`` says otherwise. Ray 2.60 enables token authentication
and keeps the token in ``~/.ray/auth_token``. The benchmark folder must be visible to every node at the same path
(a shared file system) when a cluster has several machines.

Statistics (``rliable``; Agarwal et al., "Deep Reinforcement Learning at the Edge of the Statistical Precipice",
NeurIPS 2021): a trial's **normalised score** is ``(R - R_random) / (R_best - R_random)`` with ``R`` the mean
evaluation return over the shared seeds, ``R_random`` the ``random`` baseline's and ``R_best`` the best analytic
baseline's: the highest mean return among the environment's baselines that are neither ``random`` nor oracles
(an oracle reads ground truth the learned policy does not see; oracles are reported, normalised, beside the others,
and when an environment has only oracles the best oracle is used and the report says so). Per environment and
algorithm: the interquartile mean (IQM) over seeds with a 95 % stratified-bootstrap confidence interval
(:func:`rliable.library.get_interval_estimates`, ``reps`` resamples, ``numpy.random.RandomState(0)``) and the
probability of improvement over the best baseline (:func:`rliable.metrics.probability_of_improvement`, the baseline a
single deterministic run of score 1); over the suite: the same over every environment an algorithm ran on, and the
performance profile (:func:`rliable.library.create_performance_profile`).

Output (written atomically, SIGINT held off while the files are swapped in): ``DIR/results.json`` (``trials``,
``aggregates``, ``suite``, ``baselines``, ``performance_profile``, ``metadata``), ``DIR/report.md``,
``DIR/report.html`` (figures embedded) and ``DIR/figures/*.png``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import shlex
import shutil
import signal
import socket
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.config import add_dataclass_arguments, dataclass_from_namespace
from agents.envs import env_slug
from agents.residual import parse_algo_spec
from agents.runlock import LOCK_FILE, check_unlocked, folder_lock
from agents.train import EPISODE_LOG, TrainArgs, algo_slug, list_checkpoints, plan_run, resolve_config
from vsenvs.registry import ids_of_version

__all__ = [
    "suite_table",
    "BENCHMARK_SCHEMA",
    "BenchmarkArgs",
    "Trial",
    "BenchmarkPlan",
    "parse_seeds",
    "parse_list",
    "check_address",
    "plan_benchmark",
    "run_trial",
    "run_baselines",
    "normalized_score",
    "aggregate",
    "write_benchmark_report",
    "run_benchmark",
    "build_parser",
    "main",
]

BENCHMARK_SCHEMA = "vsenvs-benchmark/1"
TRIAL_MARKER = "trial.json"
BASELINE_MARKER = "baselines.json"
#: The settings a trial's marker records; --resume refuses a marker written with other values.
TRIAL_SETTINGS = ("episodes", "eval_seed", "env_kwargs", "hyperparams", "curve_points", "curve_episodes")
#: Bootstrap resamples of the confidence intervals.
BOOTSTRAP_REPS = 2000


@dataclass
class BenchmarkArgs:
    """Arguments of ``vsenvs benchmark`` (each becomes a ``--kebab-case`` option; the docstrings are the help)."""

    envs: str | None = None
    """Environment ids, comma separated (none: every registered id)."""
    algos: str | None = None
    """Algorithms, comma separated: ppo, sac, td3, or a residual <algo>+<baseline spec> (ppo+ibvs) (none: ppo)."""
    seeds: str | None = None
    """Training seeds: a comma list and/or ranges a-b (0,1,2 or 0-4) (none: 0,1,2)."""
    timesteps: int | None = None
    """Training budget of every trial (none: n_timesteps of each env's hyperparameter entry)."""
    episodes: int | None = None
    """Evaluation episodes per policy, on the shared seeds eval_seed + i (none: 20)."""
    eval_seed: int | None = None
    """Seed of the first evaluation episode (none: 1000)."""
    curve_points: int | None = None
    """Points of each trial's evaluation curve: the policy at curve_points evenly spaced steps of training (the
    checkpoints, the last point the final model) plus the untrained policy at step 0; 0: no curve (none: 5)."""
    curve_episodes: int | None = None
    """Evaluation episodes per curve point, the first ones of the shared seeds (eval_seed + i, i < curve_episodes;
    at most --episodes) (none: 5, or --episodes if fewer)."""
    workers: int = 1
    """Trials run at once: 1 runs them one after the other in this process (no Ray); N > 1 starts a local Ray with
    N CPUs (or uses the cluster of --address)."""
    address: str | None = None
    """Address host:port of a running Ray cluster to run the trials on (ray start --head)."""
    resume: bool = False
    """Continue the benchmark in --out: run only the trials (and baseline evaluations) without a completion marker."""
    out: str | None = None
    """Benchmark folder (required)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Environment arguments of every trial and baseline, key=value (obs_mode=rgb: the pixels track, CNN policy)."""
    hyperparams: dict[str, Any] = field(default_factory=dict)
    """Hyperparameter overrides of every trial, key=value (dotted keys reach into dicts)."""
    config: str | None = None
    """A YAML file with any of these options (benchmarks/suite.yml); options given on the command line win. It may
    also hold grid: a list of {envs: [...], algos: [...]} blocks (each env x algo x seed is a trial)."""
    progress: bool = True
    """Show the live progress (trials done / running / pending, ETA) on stderr."""


@dataclass(frozen=True)
class Trial:
    """One training run of the grid."""

    env_id: str
    algo: str
    seed: int
    timesteps: int

    @property
    def folder(self) -> str:
        """``trials/<env>/<algo>/seed_<s>`` relative to the benchmark folder."""
        return f"trials/{env_slug(self.env_id)}/{algo_slug(self.algo)}/seed_{self.seed}"


@dataclass
class BenchmarkPlan:
    """A checked benchmark: the trials, the baselines of each environment, the settings shared by every task."""

    out: Path
    trials: list[Trial]
    baselines: dict[str, list[str]]
    episodes: int
    eval_seed: int
    env_kwargs: dict[str, Any]
    hyperparams: dict[str, Any]
    workers: int
    address: str | None
    resume: bool
    command: str
    settings: dict[str, Any] = field(default_factory=dict)
    curve_points: int = 5
    curve_episodes: int = 5

    @property
    def env_ids(self) -> list[str]:
        """The environments, in the order of the trials."""
        return list(dict.fromkeys(t.env_id for t in self.trials))

    @property
    def algos(self) -> list[str]:
        """The algorithm specs, in the order of the trials."""
        return list(dict.fromkeys(t.algo for t in self.trials))


# ---------------------------------------------------------------------------------------------------- parsing
def parse_list(text: Any, name: str) -> list[str]:
    """A comma list (or a YAML list) as stripped strings; commas inside ``(...)`` and ``key=value`` pieces after a
    ``:`` stay with the item before them (``ppo+ibvs:interaction=mean,depth=estimated,sac`` is two items)."""
    from agents.policies import split_policy_list

    if isinstance(text, (list, tuple)):
        items = [str(t).strip() for t in text]
    elif isinstance(text, str):
        items = split_policy_list(text)
    else:
        raise ValueError(f"{name} must be a comma-separated list, got {text!r}")
    items = [t for t in items if t]
    if not items:
        raise ValueError(f"{name} must name at least one item, got {text!r}")
    if len(set(items)) != len(items):
        raise ValueError(f"{name}: an item is given twice in {text!r}")
    return items


def parse_seeds(text: Any) -> list[int]:
    """``"0,1,2"``, ``"0-4"``, ``"0,5-7"`` or a list of integers -> the seeds (non-negative, distinct, in order).

    Raises:
        ValueError: anything else, naming ``--seeds`` and the given text.
    """
    pieces = list(text) if isinstance(text, (list, tuple)) else str(text).split(",") if isinstance(text, (str, int)) \
        else None
    if pieces is None:
        raise ValueError(f"--seeds must be a comma list of non-negative integers or ranges a-b, got {text!r}")
    seeds: list[int] = []
    for piece in pieces:
        p = str(piece).strip()
        try:
            if "-" in p.lstrip("-") and not p.startswith("-"):
                lo, hi = (int(x) for x in p.split("-", 1))
                if hi < lo:
                    raise ValueError
                seeds += list(range(lo, hi + 1))
            else:
                seeds.append(int(p))
        except ValueError:
            raise ValueError(f"--seeds must be a comma list of non-negative integers or ranges a-b (0,1,2 or 0-4), "
                             f"got {text!r}") from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds must be distinct non-negative integers, got {text!r}")
    return seeds


def check_address(address: str, timeout: float = 3.0) -> str:
    """``address`` (``host:port``, optionally ``ray://``) if a TCP connection to it opens within ``timeout`` s.

    Raises:
        ValueError: a malformed address or nothing listening there, naming ``--address``.
    """
    text = str(address).strip()
    bare = text.split("://", 1)[1] if "://" in text else text
    host, colon, port = bare.rpartition(":")
    if not colon or not host or not port.isdigit():
        raise ValueError(f"--address must be host:port of a Ray cluster's head (e.g. 127.0.0.1:6379), got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise ValueError(f"--address {address!r}: no Ray cluster reachable at {host}:{port} within {timeout:g} s "
                         f"({exc}); start one with 'ray start --head' or run without --address") from None
    return text


def _load_config(path: str) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"--config {path!r} does not exist")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"--config {path!r} is not valid YAML ({exc})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"--config {path!r} must be a mapping of benchmark options")
    known = {f.name for f in dataclasses.fields(BenchmarkArgs)} - {"config", "out", "resume", "address", "progress",
                                                                    "workers"} | {"grid"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"--config {path!r}: unknown option(s) {', '.join(unknown)}; accepted: "
                         f"{', '.join(sorted(known))}")
    return data


def _positive(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def plan_benchmark(args: BenchmarkArgs, command: str | None = None) -> BenchmarkPlan:
    """Resolve and check the whole benchmark (module docstring); nothing is written and nothing trained.

    Raises:
        ValueError: an unknown env id, algorithm or residual baseline, hyperparameters an algorithm rejects, bad env
            kwargs, unparsable ``--seeds``, a non-positive count, an unreachable ``--address``, a missing ``--out``,
            an ``--out`` that holds something else (or a benchmark, without ``--resume``), or a folder in use.
    """

    cfg = _load_config(args.config) if args.config else {}
    def get(name: str, default: Any) -> Any:
        value = getattr(args, name)
        return value if value not in (None, {}) else cfg.get(name, default)

    if not args.out:
        raise ValueError("--out is required: the benchmark folder")
    workers = _positive("--workers", args.workers)
    seeds = parse_seeds(get("seeds", "0,1,2"))
    episodes = _positive("--episodes", get("episodes", 20))
    eval_seed = get("eval_seed", 1000)
    if isinstance(eval_seed, bool) or not isinstance(eval_seed, int) or eval_seed < 0:
        raise ValueError(f"--eval-seed must be a non-negative integer, got {eval_seed!r}")
    timesteps = get("timesteps", None)
    if timesteps is not None:
        _positive("--timesteps", timesteps)
    curve_points = get("curve_points", 5)
    if isinstance(curve_points, bool) or not isinstance(curve_points, int) or curve_points < 0:
        raise ValueError(f"--curve-points must be a non-negative integer (0: no evaluation curve), got "
                         f"{curve_points!r}")
    curve_episodes = get("curve_episodes", None)
    if curve_episodes is None:
        curve_episodes = min(5, episodes)
    _positive("--curve-episodes", curve_episodes)
    if curve_episodes > episodes:
        raise ValueError(f"--curve-episodes must be at most --episodes ({episodes}): the curve's episodes are the "
                         f"first ones of the final evaluation's seeds, got {curve_episodes!r}")
    env_kwargs = dict(get("env_kwargs", {}) or {})
    hyperparams = dict(get("hyperparams", {}) or {})
    if args.envs is not None or args.algos is not None or "grid" not in cfg:
        blocks = [{"envs": get("envs", None), "algos": get("algos", "ppo")}]
    else:
        blocks = cfg["grid"]
        if not isinstance(blocks, list) or not all(isinstance(b, dict) and set(b) <= {"envs", "algos"}
                                                   for b in blocks):
            raise ValueError(f"--config {args.config!r}: grid must be a list of {{envs: [...], algos: [...]}}")
    pairs: list[tuple[str, str]] = []
    for block in blocks:
        # a block without envs: the v0 suite (the committed run; the -v1 ids are named explicitly)
        envs = parse_list(block["envs"], "--envs") if block.get("envs") is not None else list(ids_of_version(0))
        algos = parse_list(block.get("algos") or "ppo", "--algos")
        for env_id in envs:
            for algo in algos:
                if (env_id, algo) not in pairs:
                    pairs.append((env_id, algo))
    trials: list[Trial] = []
    baselines_of: dict[str, list[str]] = {}
    for env_id, algo in pairs:
        parse_algo_spec(algo)
        targs = TrainArgs(env=env_id, algo=algo, timesteps=timesteps, seed=seeds[0], env_kwargs=env_kwargs,
                          hyperparams=hyperparams, eval_episodes=episodes, eval_seed=eval_seed,
                          baselines=None if env_id not in baselines_of else [], progress_bar=False)
        try:
            plan = plan_run(targs, check_folder=False)
        except ValueError as exc:
            raise ValueError(f"{env_id} x {algo}: {exc}") from exc
        if env_id not in baselines_of:
            baselines_of[env_id] = list(plan.eval_specs)
        for s in seeds:
            config = plan.config if s == seeds[0] else resolve_config(dataclasses.replace(targs, seed=s))
            trials.append(Trial(env_id=plan.config.env, algo=algo, seed=s, timesteps=config.n_timesteps))
    address = check_address(args.address) if args.address else None
    if workers > 1 or address:
        try:
            import ray  # noqa: F401
        except ImportError as exc:
            raise ValueError("--workers > 1 and --address run the trials on Ray, which is not installed: "
                             "pip install 'vsenvs[ray]'") from exc
    out = Path(args.out).resolve()
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r} is a file; give a folder")
    check_unlocked(out)
    if out.is_dir() and any(p.name != LOCK_FILE for p in out.iterdir()):
        if not (out / "benchmark.yml").is_file():
            raise ValueError(f"--out {str(out)!r} is a non-empty folder that is not a benchmark; choose another")
        if not args.resume:
            raise ValueError(f"--out {str(out)!r} holds a benchmark; continue it with --resume or choose another "
                             "--out")
    settings = {"episodes": episodes, "eval_seed": eval_seed, "env_kwargs": env_kwargs, "hyperparams": hyperparams,
                "curve_points": curve_points, "curve_episodes": curve_episodes}
    return BenchmarkPlan(out=out, trials=trials, baselines=baselines_of, episodes=episodes, eval_seed=eval_seed,
                         env_kwargs=env_kwargs, hyperparams=hyperparams, workers=workers, address=address,
                         resume=bool(args.resume), command=command if command is not None else shlex.join(sys.argv),
                         settings=settings, curve_points=curve_points, curve_episodes=curve_episodes)


# ---------------------------------------------------------------------------------------------------- tasks
def _atomic_json(path: Path, data: Any) -> None:
    from agents.report import dump_results

    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(dump_results(data) if isinstance(data, dict) else json.dumps(data))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _read_marker(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def _learning_curve(path: Path, timesteps: int, bins: int = 20) -> dict[str, list[float]]:
    """Mean training-episode return per step bin (``train_episodes.csv``; NaN-free: empty bins are dropped)."""
    rows = []
    if path.is_file():
        for line in path.read_text(encoding="utf-8").splitlines()[1:]:
            parts = line.split(",")
            if len(parts) == 3:
                rows.append((int(parts[0]), float(parts[1])))
    edges = np.linspace(0, max(timesteps, 1), bins + 1)
    steps, returns = [], []
    arr = np.asarray(rows, dtype=np.float64).reshape(-1, 2)
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (arr[:, 0] > lo) & (arr[:, 0] <= hi)
        if np.any(sel):
            steps.append(float(hi))
            returns.append(float(np.mean(arr[sel, 1])))
    return {"steps": steps, "returns": returns}


def _initial_checkpoint(folder: Path) -> Any:
    """A callback that saves the untrained policy (and its VecNormalize statistics, those of the first reset) as
    ``checkpoints/model_0_steps.zip`` when training starts, named like CheckpointCallback's checkpoints."""
    from stable_baselines3.common.callbacks import BaseCallback

    class InitialCheckpoint(BaseCallback):
        def _on_training_start(self) -> None:
            if self.model.num_timesteps != 0:
                return
            folder.mkdir(parents=True, exist_ok=True)
            self.model.save(str(folder / "model_0_steps.zip"))
            norm = self.model.get_vec_normalize_env()
            if norm is not None:
                norm.save(str(folder / "model_vecnormalize_0_steps.pkl"))

        def _on_step(self) -> bool:
            return True

    return InitialCheckpoint()


def curve_checkpoints(run_dir: Path, points: int, trained_timesteps: int) -> list[tuple[int, Path]]:
    """The models of a trial's evaluation curve: ``(step, model file)`` for the untrained policy (step 0, when
    saved), the first ``points - 1`` checkpoints before the end of training and the final ``model.zip``.

    The final model, not the checkpoint at the budget, is the last point: a checkpoint is saved inside a rollout, so
    the one at the budget misses PPO's last gradient update. Each model file has its own VecNormalize statistics
    next to it (:func:`agents.policies.vecnormalize_path`).
    """
    found = list_checkpoints(run_dir / "checkpoints")
    start = [c for c in found if c[0] == 0]
    middle = [c for c in found if 0 < c[0] < trained_timesteps][:max(points - 1, 0)]
    return [*start, *middle, (int(trained_timesteps), run_dir / "model.zip")]


def _eval_curve(task: Mapping[str, Any], result: Any) -> dict[str, Any]:
    """Mean deterministic evaluation return over the first ``curve_episodes`` shared seeds at each curve point
    (:func:`curve_checkpoints`): the models evaluated in one call of :func:`agents.evaluate.evaluate`, one
    environment for all of them, as the final evaluation runs the model beside the baselines."""
    from agents.evaluate import evaluate

    config = result.config
    points = curve_checkpoints(Path(result.run_dir), int(task["curve_points"]), int(result.model.num_timesteps))
    labels = [f"{config.model_label}@{step}" for step, _ in points]
    res = evaluate(config.env, [f"{config.model_label}:{path}" for _, path in points],
                   episodes=int(task["curve_episodes"]), seed=int(task["eval_seed"]), env_kwargs=config.env_kwargs,
                   labels=labels, progress=False, command=task.get("command", "vsenvs benchmark"))
    returns = [float(np.mean([float(r["metrics"]["return"]) for r in res["episodes"] if r["policy"] == label]))
               for label in labels]
    return {"steps": [int(step) for step, _ in points], "returns": returns}


def _node() -> dict[str, str]:
    node = {"host": socket.gethostname(), "pid": str(os.getpid()), "node_id": "local"}
    if "ray" in sys.modules:
        import ray

        if ray.is_initialized():
            with contextlib.suppress(Exception):
                node["node_id"] = ray.get_runtime_context().get_node_id()
    return node


def run_trial(task: Mapping[str, Any]) -> dict[str, Any]:
    """Train and evaluate one trial (``task``: ``out``, ``env_id``, ``algo``, ``seed``, ``timesteps``, ``episodes``,
    ``eval_seed``, ``env_kwargs``, ``hyperparams``) and write its marker; returns the marker's content.

    A folder left by an interrupted attempt (no marker) is removed first: the trial restarts from step 0, so its
    result is that of an uninterrupted run.
    """
    import torch

    from agents.report import load_results
    from agents.train import train

    torch.set_num_threads(1)
    folder = Path(task["out"]) / task["folder"]
    if folder.exists():
        shutil.rmtree(folder)
    started = time.time()
    points = int(task.get("curve_points", 0))
    budget = int(task["timesteps"])
    args = TrainArgs(env=task["env_id"], algo=task["algo"], timesteps=budget, seed=int(task["seed"]),
                     env_kwargs=dict(task["env_kwargs"]), hyperparams=dict(task["hyperparams"]), out=str(folder),
                     eval_episodes=int(task["episodes"]), eval_seed=int(task["eval_seed"]), baselines=[],
                     progress_bar=False, torch_threads=1,
                     checkpoint_freq=max(budget // points, 1) if points else max(budget // 4, 1))
    result = train(args, callbacks=[_initial_checkpoint(folder / "checkpoints")] if points else [],
                   command=task.get("command", "vsenvs benchmark"))
    results = load_results(result.report_dir)
    curve_started = time.time()
    curve = _eval_curve(task, result) if points else {"steps": [], "returns": []}
    curve_time = round(time.time() - curve_started, 3)
    metrics = [r["metrics"] for r in results["episodes"]]
    returns = [float(m["return"]) for m in metrics]
    means = {k: float(np.nanmean([m[k] for m in metrics])) if any(math.isfinite(m[k]) for m in metrics) else None
             for k in metrics[0]}
    marker = {
        "schema": BENCHMARK_SCHEMA,
        "trial": {k: task[k] for k in ("env_id", "algo", "seed", "timesteps")},
        "settings": {k: task[k] for k in TRIAL_SETTINGS},
        "trained_timesteps": int(result.model.num_timesteps),
        "mean_return": float(np.mean(returns)),
        "returns": returns,
        "success_rate": float(np.mean([m["success"] for m in metrics])),
        "metric_means": means,
        "eval_curve": curve,
        "learning_curve": _learning_curve(folder / EPISODE_LOG, int(task["timesteps"])),
        "report": str(Path(task["folder"]) / "report"),
        "node": _node(),
        "wall_time_s": round(time.time() - started, 3),
        "eval_curve_wall_time_s": curve_time,
    }
    _atomic_json(folder / TRIAL_MARKER, marker)
    return marker


def run_baselines(task: Mapping[str, Any]) -> dict[str, Any]:
    """Evaluate an environment's baselines once on the shared seeds (``task``: ``out``, ``env_id``, ``specs``,
    ``episodes``, ``eval_seed``, ``env_kwargs``) into ``baselines/<env>/report`` and write the marker."""
    from agents.evaluate import evaluate
    from agents.report import write_report

    folder = Path(task["out"]) / task["folder"]
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    started = time.time()
    results = evaluate(task["env_id"], list(task["specs"]), episodes=int(task["episodes"]),
                       seed=int(task["eval_seed"]), env_kwargs=dict(task["env_kwargs"]), progress=False,
                       command=task.get("command", "vsenvs benchmark"))
    write_report(results, folder / "report")
    out: dict[str, Any] = {}
    for p in results["policies"]:
        rows = [r["metrics"] for r in results["episodes"] if r["policy"] == p["label"]]
        out[p["label"]] = {"mean_return": float(np.mean([m["return"] for m in rows])),
                           "success_rate": float(np.mean([m["success"] for m in rows])),
                           "oracle": bool(p.get("oracle")), "name": p["spec"].split(":")[0],
                           "returns": [float(m["return"]) for m in rows]}
    marker = {"schema": BENCHMARK_SCHEMA, "env_id": task["env_id"], "specs": list(task["specs"]),
              "settings": {k: task[k] for k in ("episodes", "eval_seed", "env_kwargs")}, "baselines": out,
              "report": str(Path(task["folder"]) / "report"), "node": _node(),
              "wall_time_s": round(time.time() - started, 3)}
    _atomic_json(folder / BASELINE_MARKER, marker)
    return marker


def _tasks(plan: BenchmarkPlan) -> list[dict[str, Any]]:
    tasks: list[dict[str, Any]] = []
    for t in plan.trials:
        tasks.append({"kind": "trial", "out": str(plan.out), "folder": t.folder, "env_id": t.env_id,
                      "algo": t.algo, "seed": t.seed, "timesteps": t.timesteps, "episodes": plan.episodes,
                      "eval_seed": plan.eval_seed, "env_kwargs": plan.env_kwargs, "hyperparams": plan.hyperparams,
                      "curve_points": plan.curve_points, "curve_episodes": plan.curve_episodes,
                      "command": plan.command})
    # The baseline evaluations after the trials: short tasks fill the gaps left by the long ones.
    for env_id, specs in plan.baselines.items():
        tasks.append({"kind": "baselines", "out": str(plan.out), "folder": f"baselines/{env_slug(env_id)}",
                      "env_id": env_id, "specs": specs, "episodes": plan.episodes, "eval_seed": plan.eval_seed,
                      "env_kwargs": plan.env_kwargs, "command": plan.command})
    return tasks


def _plain(x: Any) -> Any:
    return json.loads(json.dumps(x))


def _finished(task: Mapping[str, Any]) -> dict[str, Any] | None:
    """The marker of a finished task, None if it has to run; ValueError when it was run with other settings."""
    folder = Path(task["out"]) / task["folder"]
    if task["kind"] == "trial":
        marker = _read_marker(folder / TRIAL_MARKER)
        if marker is None:
            return None
        want = {"trial": {k: task[k] for k in ("env_id", "algo", "seed", "timesteps")},
                "settings": {k: task[k] for k in TRIAL_SETTINGS}}
        got = {"trial": marker.get("trial"), "settings": marker.get("settings")}
    else:
        marker = _read_marker(folder / BASELINE_MARKER)
        if marker is None:
            return None
        want = {"specs": list(task["specs"]), "settings": {k: task[k] for k in ("episodes", "eval_seed",
                                                                                 "env_kwargs")}}
        got = {"specs": marker.get("specs"), "settings": marker.get("settings")}
    if _plain(want) != _plain(got):
        raise ValueError(f"--resume: {str(folder)!r} was run with other settings ({json.dumps(_plain(got))}) than "
                         f"this benchmark ({json.dumps(_plain(want))}); use another --out")
    return marker


def _execute(task: Mapping[str, Any]) -> dict[str, Any]:
    return run_trial(task) if task["kind"] == "trial" else run_baselines(task)


class _Progress:
    """Trials done / running / pending with an ETA (tqdm on stderr; silent when disabled)."""

    def __init__(self, total: int, done: int, enabled: bool) -> None:
        self.total, self.done, self.running = total, done, 0
        self.bar = None
        if enabled:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, initial=done, desc="benchmark", unit="task", file=sys.stderr,
                            dynamic_ncols=True)
            self._post()

    def _post(self) -> None:
        if self.bar is not None:
            pending = self.total - self.done - self.running
            self.bar.set_postfix_str(f"done {self.done}, running {self.running}, pending {pending}")

    def set_running(self, n: int) -> None:
        self.running = n
        self._post()

    def finished(self, label: str) -> None:
        self.done += 1
        self.running = max(self.running - 1, 0)
        if self.bar is not None:
            self.bar.update(1)
            self.bar.write(f"finished {label}", file=sys.stderr)
        self._post()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _label(task: Mapping[str, Any]) -> str:
    if task["kind"] == "trial":
        return f"{task['env_id']} {task['algo']} seed {task['seed']}"
    return f"{task['env_id']} baselines"


def _ray_execute(task: Mapping[str, Any]) -> dict[str, Any]:
    return _execute(task)


def _run_on_ray(todo: list[dict[str, Any]], plan: BenchmarkPlan, progress: _Progress,
                on_result: Callable[[dict[str, Any], dict[str, Any]], None]) -> None:
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray

    started_here = False
    if not ray.is_initialized():
        if plan.address:
            ray.init(address=plan.address, log_to_driver=False)
        else:
            ray.init(num_cpus=plan.workers, include_dashboard=False, log_to_driver=False)
        started_here = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_execute)
        in_flight = {}
        queue = list(todo)
        limit = plan.workers if not plan.address else max(plan.workers, int(ray.cluster_resources().get("CPU", 1)))
        while queue or in_flight:
            while queue and len(in_flight) < limit:
                task = queue.pop(0)
                in_flight[remote.remote(task)] = task
            progress.set_running(len(in_flight))
            ready: list[Any] = []
            while not ready:  # a timeout, so that Ctrl-C (KeyboardInterrupt) is seen between the waits
                ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=1.0)
            task = in_flight.pop(ready[0])
            on_result(task, ray.get(ready[0]))
    finally:
        if started_here:
            ray.shutdown()


def run_benchmark(args: BenchmarkArgs, command: str | None = None) -> dict[str, Any]:
    """Plan (every check first), run the unfinished tasks, aggregate and write the report; returns results.json's
    content. The benchmark folder is locked while it runs."""
    plan = plan_benchmark(args, command=command)
    tasks = _tasks(plan)
    with folder_lock(plan.out):
        bench_file = plan.out / "benchmark.yml"
        description = {"schema": BENCHMARK_SCHEMA, "settings": _plain(plan.settings),
                       "trials": [dataclasses.asdict(t) for t in plan.trials], "baselines": plan.baselines}
        # The plan of this run (a resumed run may give the unfinished trials other budgets), swapped in atomically.
        staged = bench_file.with_name(bench_file.name + ".tmp")
        staged.write_text(yaml.safe_dump(description, sort_keys=False), encoding="utf-8")
        os.replace(staged, bench_file)
        with open(plan.out / "command.txt", "a", encoding="utf-8") as fh:
            fh.write(plan.command + "\n")
        markers: dict[str, dict[str, Any]] = {}
        todo = []
        for task in tasks:
            marker = _finished(task)
            if marker is None:
                todo.append(task)
            else:
                markers[task["folder"]] = marker
        progress = _Progress(len(tasks), len(tasks) - len(todo), bool(args.progress))

        def on_result(task: dict[str, Any], marker: dict[str, Any]) -> None:
            markers[task["folder"]] = marker
            progress.finished(_label(task))

        started = time.time()
        try:
            if plan.workers == 1 and not plan.address:
                for task in todo:
                    progress.set_running(1)
                    on_result(task, _execute(task))
            else:
                _run_on_ray(todo, plan, progress, on_result)
        finally:
            progress.close()
        results = aggregate(plan, markers)
        results["metadata"]["wall_time_s"] = round(time.time() - started, 3)
        results["metadata"]["tasks_run"] = len(todo)
        write_benchmark_report(results, plan.out)
    return results


# ---------------------------------------------------------------------------------------------------- statistics
def normalized_score(mean_return: float, random_return: float, best_return: float) -> float:
    """``(R - R_random) / (R_best - R_random)``; NaN when the best baseline does no better than random."""
    span = best_return - random_return
    if not math.isfinite(span) or span < 1e-12:  # a best baseline below random would flip every score's sign
        return math.nan
    return float((mean_return - random_return) / span)


def _iqm_interval(scores: np.ndarray, reps: int = BOOTSTRAP_REPS) -> tuple[float, list[float]]:
    """rliable's IQM of a (runs, tasks) score matrix and its 95 % stratified-bootstrap interval, reproducibly.

    rliable 1.2.0's ``StratifiedBootstrap.update_indices`` draws its resamples with ``np.random.choice``, numpy's
    global generator, whatever ``random_state`` says: the global generator is seeded (0) for the call and its state
    restored afterwards. (With a single task and three runs the percentile interval is, with all but certainty,
    the range of the runs, which hid this; over several tasks two calls differed in the third decimal.)
    """
    import warnings

    from rliable import library as rly
    from rliable import metrics

    state = np.random.get_state()  # noqa: NPY002 (rliable reads it)
    try:
        np.random.seed(0)  # noqa: NPY002 (rliable reads it)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)
            point, interval = rly.get_interval_estimates(
                {"x": scores}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps,
                random_state=np.random.RandomState(0))
    finally:
        np.random.set_state(state)  # noqa: NPY002 (rliable reads it)
    return float(point["x"][0]), [float(interval["x"][0, 0]), float(interval["x"][1, 0])]


def _best_baseline(baselines: Mapping[str, Mapping[str, Any]]) -> tuple[str | None, str | None, bool]:
    """(best label, random label, best is an oracle)."""
    random_label = next((k for k, v in baselines.items() if v["name"] == "random"), None)
    candidates = {k: v for k, v in baselines.items() if v["name"] != "random" and not v["oracle"]}
    oracle = False
    if not candidates:
        candidates = {k: v for k, v in baselines.items() if v["name"] != "random"}
        oracle = bool(candidates)
    if not candidates:
        return None, random_label, False
    best = max(candidates, key=lambda k: candidates[k]["mean_return"])  # a tie: the first in the env's list
    return best, random_label, oracle


def aggregate(plan: BenchmarkPlan, markers: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The content of results.json from the task markers (module docstring)."""
    from rliable import library as rly
    from rliable import metrics

    baselines_out: dict[str, Any] = {}
    norm: dict[str, tuple[float, float, str | None]] = {}
    for env_id in plan.env_ids:
        b = markers[f"baselines/{env_slug(env_id)}"]["baselines"]
        best, random_label, best_is_oracle = _best_baseline(b)
        r_rand = b[random_label]["mean_return"] if random_label else math.nan
        r_best = b[best]["mean_return"] if best else math.nan
        norm[env_id] = (r_rand, r_best, best)
        baselines_out[env_id] = {
            "best": best, "best_is_oracle": best_is_oracle, "random": random_label,
            "policies": {k: {"mean_return": v["mean_return"], "success_rate": v["success_rate"], "oracle": v["oracle"],
                             "normalized_score": normalized_score(v["mean_return"], r_rand, r_best)}
                         for k, v in b.items()},
        }
    trials = []
    for t in plan.trials:
        m = markers[t.folder]
        r_rand, r_best, _ = norm[t.env_id]
        trials.append({"env_id": t.env_id, "algo": t.algo, "seed": t.seed, "timesteps": t.timesteps,
                       "trained_timesteps": m["trained_timesteps"], "mean_return": m["mean_return"],
                       "normalized_score": normalized_score(m["mean_return"], r_rand, r_best),
                       "success_rate": m["success_rate"], "returns": m["returns"],
                       "metric_means": m["metric_means"], "eval_curve": m["eval_curve"],
                       "learning_curve": m["learning_curve"],
                       "folder": t.folder, "node": m["node"], "wall_time_s": m["wall_time_s"],
                       "eval_curve_wall_time_s": m.get("eval_curve_wall_time_s")})
    aggregates = []
    matrices: dict[str, dict[str, np.ndarray]] = {}
    for env_id in plan.env_ids:
        for algo in plan.algos:
            rows = [t for t in trials if t["env_id"] == env_id and t["algo"] == algo]
            if not rows:
                continue
            scores = np.asarray([[t["normalized_score"]] for t in sorted(rows, key=lambda t: t["seed"])])
            entry: dict[str, Any] = {"env_id": env_id, "algo": algo, "n_seeds": len(rows),
                                     "mean_return": float(np.mean([t["mean_return"] for t in rows])),
                                     "success_rate": float(np.mean([t["success_rate"] for t in rows])),
                                     "best_baseline": norm[env_id][2]}
            if np.all(np.isfinite(scores)):
                entry["iqm"], entry["ci"] = _iqm_interval(scores)
                entry["prob_improvement"] = float(metrics.probability_of_improvement(scores, np.ones((1, 1))))
                matrices.setdefault(algo, {})[env_id] = scores[:, 0]
            else:
                entry["iqm"], entry["ci"], entry["prob_improvement"] = math.nan, [math.nan, math.nan], math.nan
            aggregates.append(entry)
    suite = []
    score_dict: dict[str, np.ndarray] = {}
    for algo, per_env in matrices.items():
        n = {len(v) for v in per_env.values()}
        if len(n) != 1:
            continue
        mat = np.stack([per_env[e] for e in plan.env_ids if e in per_env], axis=1)
        score_dict[algo] = mat
        iqm, ci = _iqm_interval(mat)
        suite.append({"algo": algo, "envs": [e for e in plan.env_ids if e in per_env], "iqm": iqm, "ci": ci,
                      "prob_improvement": float(metrics.probability_of_improvement(mat, np.ones((1, mat.shape[1]))))})
    profile: dict[str, Any] = {}
    if score_dict:
        finite = np.concatenate([m.reshape(-1) for m in score_dict.values()])
        hi = max(1.5, float(np.max(finite)) + 0.1)
        lo = min(0.0, float(np.min(finite)) - 0.1)
        taus = np.linspace(lo, hi, 81)
        # The point estimates are exact fractions of runs; only the (unused) intervals are bootstrapped.
        point, _ = rly.create_performance_profile(score_dict, taus, reps=100)
        profile = {"tau": taus.tolist(), "profiles": {k: np.asarray(v).tolist() for k, v in point.items()}}
    meta = {"schema": BENCHMARK_SCHEMA, "command": plan.command, "out": str(plan.out),
            "envs": plan.env_ids, "algos": plan.algos, "seeds": sorted({t.seed for t in plan.trials}),
            "episodes": plan.episodes, "eval_seeds": [plan.eval_seed + i for i in range(plan.episodes)],
            "curve_points": plan.curve_points, "curve_episodes": plan.curve_episodes,
            "env_kwargs": plan.env_kwargs, "hyperparams": plan.hyperparams, "workers": plan.workers,
            "address": plan.address, "bootstrap_reps": BOOTSTRAP_REPS,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    return {"schema": BENCHMARK_SCHEMA, "metadata": meta, "trials": trials, "aggregates": aggregates,
            "suite": suite, "baselines": baselines_out, "performance_profile": profile}


# ---------------------------------------------------------------------------------------------------- report
def _f(x: Any, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def _pct(x: Any) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.0f} %"


def _best_cells(baselines: Mapping[str, Any], digits: int) -> list[str]:
    """The suite tables' cells of an environment's best baseline: its label, mean return and success rate."""
    best = baselines["best"]
    if not best:
        return ["-", "-", "-"]
    return [best + (" (oracle)" if baselines["best_is_oracle"] else ""),
            _f(baselines["policies"][best]["mean_return"], digits), _pct(baselines["policies"][best]["success_rate"])]


def _suite_table(results: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    algos = results["metadata"]["algos"]
    header = ["environment", "best baseline", "its return", "its success"]
    for a in algos:
        header += [f"{a}: IQM score [95 % CI]", f"{a}: success", f"{a}: P(> best)"]
    rows = []
    agg = {(a["env_id"], a["algo"]): a for a in results["aggregates"]}
    for env_id in results["metadata"]["envs"]:
        row = [env_slug(env_id), *_best_cells(results["baselines"][env_id], 2)]
        for a in algos:
            e = agg.get((env_id, a))
            if e is None:
                row += ["", "", ""]
                continue
            row += [f"{_f(e['iqm'], 2)} [{_f(e['ci'][0], 2)}, {_f(e['ci'][1], 2)}] (n={e['n_seeds']})",
                    _pct(e["success_rate"]), _f(e["prob_improvement"], 2)]
        rows.append(row)
    return header, rows


def suite_table(results: Mapping[str, Any]) -> str:
    """The suite table in long form, one row per environment and algorithm (the README's table): the best
    baseline with its mean return and success rate, then the algorithm's mean return over its seeds, IQM normalised
    score [95 % CI], success rate and probability of improvement over that baseline. Markdown."""
    from agents.report import _md_table

    agg = {(a["env_id"], a["algo"]): a for a in results["aggregates"]}
    rows = []
    for env_id in results["metadata"]["envs"]:
        base = _best_cells(results["baselines"][env_id], 1)
        for algo in results["metadata"]["algos"]:
            e = agg.get((env_id, algo))
            if e is None:
                continue
            rows.append([env_slug(env_id), *base, f"{algo} (n={e['n_seeds']})", _f(e["mean_return"], 1),
                         f"{_f(e['iqm'], 2)} [{_f(e['ci'][0], 2)}, {_f(e['ci'][1], 2)}]", _pct(e["success_rate"]),
                         _f(e["prob_improvement"], 2)])
    header = ["environment", "best baseline", "its return", "its success", "algorithm (seeds)", "return",
              "IQM score [95 % CI]", "success", "P(> best)"]
    return _md_table(header, rows)


def _env_results(results: Mapping[str, Any], out: Path, env_id: str) -> dict[str, Any] | None:
    """One evaluation result per environment: its baselines and each algorithm (the episodes of every seed pooled),
    in the form agents.report tabulates."""
    from agents.report import load_results

    folder = out / "baselines" / env_slug(env_id) / "report"
    try:
        merged = load_results(folder)
    except ValueError:
        return None
    algo_rows: list[dict[str, Any]] = []
    policies = []
    for algo in results["metadata"]["algos"]:
        trials = [t for t in results["trials"] if t["env_id"] == env_id and t["algo"] == algo]
        if not trials:
            continue
        policies.append({"label": algo, "spec": algo, "kind": "model", "oracle": False, "display": algo})
        for t in sorted(trials, key=lambda t: t["seed"]):
            try:
                r = load_results(out / t["folder"] / "report")
            except ValueError:
                continue
            for row in r["episodes"]:
                algo_rows.append({**row, "policy": algo, "episode": len([x for x in algo_rows
                                                                         if x["policy"] == algo])})
    merged["policies"] = policies + merged["policies"]
    merged["episodes"] = algo_rows + merged["episodes"]
    return merged


def _curve_figure(results: Mapping[str, Any]) -> bytes:
    """Per environment, each algorithm's evaluation curve: the mean over the seeds of the mean deterministic
    evaluation return at each curve point, the band spanning the seeds' min to max (``eval_curve`` of the trials);
    the best baseline's and random's evaluation returns as horizontal lines."""
    from agents.report import _colors, _new_figure, _png

    envs = results["metadata"]["envs"]
    cols = min(len(envs), 3)
    rows = int(math.ceil(len(envs) / cols))
    fig, _ = _new_figure(4.2 * cols, 3.2 * rows)
    for i, env_id in enumerate(envs):
        ax = fig.add_subplot(rows, cols, i + 1)
        for color, algo in zip(_colors(len(results["metadata"]["algos"])), results["metadata"]["algos"]):
            curves = [t["eval_curve"] for t in results["trials"]
                      if t["env_id"] == env_id and t["algo"] == algo and t.get("eval_curve", {}).get("steps")]
            if not curves:
                continue
            grid = sorted({s for c in curves for s in c["steps"]})
            values = np.full((len(curves), len(grid)), np.nan)
            for k, c in enumerate(curves):
                values[k] = np.interp(grid, c["steps"], c["returns"], left=np.nan, right=np.nan)
            with np.errstate(all="ignore"):
                mean = np.nanmean(values, axis=0)
                lo, hi = np.nanmin(values, axis=0), np.nanmax(values, axis=0)
            ax.plot(grid, mean, color=color, marker="o", markersize=3, label=f"{algo} (mean of {len(curves)} seeds)")
            ax.fill_between(grid, lo, hi, color=color, alpha=0.2, linewidth=0)
        b = results["baselines"][env_id]
        if b["best"]:
            ax.axhline(b["policies"][b["best"]]["mean_return"], color="k", linestyle="--", linewidth=1,
                       label=f"{b['best']} (best baseline)")
        if b["random"]:
            ax.axhline(b["policies"][b["random"]]["mean_return"], color="0.5", linestyle=":", linewidth=1,
                       label="random")
        ax.set_title(env_slug(env_id), fontsize=9)
        ax.set_xlabel("training steps", fontsize=8)
        ax.set_ylabel("mean evaluation return", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6)
    return _png(fig)


def _profile_figure(results: Mapping[str, Any]) -> bytes | None:
    from agents.report import _colors, _new_figure, _png

    prof = results.get("performance_profile") or {}
    if not prof:
        return None
    fig, _ = _new_figure(6.0, 4.0)
    ax = fig.add_subplot(1, 1, 1)
    for color, (algo, values) in zip(_colors(len(prof["profiles"])), prof["profiles"].items()):
        ax.plot(prof["tau"], values, color=color, label=algo)
    ax.axvline(1.0, color="k", linestyle="--", linewidth=1, label="best baseline")
    ax.axvline(0.0, color="0.5", linestyle=":", linewidth=1, label="random")
    ax.set_xlabel("normalised score tau")
    ax.set_ylabel("fraction of runs with score > tau")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _png(fig)


_NOTES = (
    "Normalised score of a trial: (R - R_random) / (R_best - R_random), R the mean evaluation return on the shared "
    "seeds; 0 = random, 1 = the best analytic baseline (the highest mean return among the baselines that are neither "
    "random nor oracles), > 1 = better than it. IQM: interquartile mean over the seeds with a 95 % stratified-"
    "bootstrap confidence interval (rliable); P(> best): probability of improvement over the best baseline. "
    "Success: the fraction of evaluation episodes that succeeded, over every seed. Learning curves: evaluation "
    "return vs training steps; at each point (the untrained policy at step 0, the checkpoints, the final model) the "
    "policy with its own VecNormalize statistics acts deterministically on the first curve-episodes shared seeds; "
    "the line is the mean over the seeds of their mean return, the band spans the seeds' min to max; the best "
    "baseline's (dashed) and random's (dotted) mean evaluation returns as horizontal lines. The training-episode "
    "returns (stochastic policy, training seeds) are in results.json as learning_curve, not plotted."
)


def _sections(results: Mapping[str, Any], out: Path) -> list[tuple[str, list[str], list[list[str]]]]:
    from agents.report import _table_rows, summarize

    sections = []
    for env_id in results["metadata"]["envs"]:
        merged = _env_results(results, out, env_id)
        if merged is None:
            continue
        header, rows, _ = _table_rows(merged, summarize(merged))
        sections.append((env_id, header, rows))
    return sections


def _trial_rows(results: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    header = ["environment", "algo", "seed", "steps", "mean return", "normalised score", "success", "node",
              "wall time (s)"]
    rows = [[env_slug(t["env_id"]), t["algo"], str(t["seed"]), str(t["trained_timesteps"]), _f(t["mean_return"], 3),
             _f(t["normalized_score"], 3), _pct(t["success_rate"]), str(t["node"].get("node_id", ""))[:12],
             f"{t['wall_time_s']:.0f}"] for t in results["trials"]]
    return header, rows


def _baseline_rows(results: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    header = ["environment", "baseline", "mean return", "normalised score", "success"]
    rows = []
    for env_id, b in results["baselines"].items():
        for label, v in b["policies"].items():
            name = label + (" (oracle)" if v["oracle"] else "") + (" **best**" if label == b["best"] else "")
            rows.append([env_slug(env_id), name, _f(v["mean_return"], 3), _f(v["normalized_score"], 3),
                         _pct(v["success_rate"])])
    return header, rows


def _curve_text(meta: Mapping[str, Any]) -> str:
    points = int(meta.get("curve_points", 0))
    if not points:
        return "none (--curve-points 0)"
    return (f"{points} points of training (the last the final model) and step 0, {meta['curve_episodes']} "
            f"deterministic episodes each (reset seeds {meta['eval_seeds'][0]} .. "
            f"{meta['eval_seeds'][0] + meta['curve_episodes'] - 1})")


def render_benchmark_markdown(results: Mapping[str, Any], out: Path, figures: Sequence[str]) -> str:
    """The Markdown report of a benchmark."""
    from agents.report import _md_table

    meta = results["metadata"]
    parts = ["# Suite benchmark", "", f"- **command**: `{meta['command']}`",
             f"- **environments**: {', '.join(meta['envs'])}", f"- **algorithms**: {', '.join(meta['algos'])}",
             f"- **seeds**: {', '.join(map(str, meta['seeds']))}",
             f"- **evaluation**: {meta['episodes']} episodes, reset seeds {meta['eval_seeds'][0]} .. "
             f"{meta['eval_seeds'][-1]}", f"- **evaluation curves**: {_curve_text(meta)}",
             f"- **env kwargs**: `{json.dumps(meta['env_kwargs'], sort_keys=True)}`",
             f"- **created**: {meta['created']}", "", "## Suite", "", _md_table(*_suite_table(results)), "", _NOTES, ""]
    if results["suite"]:
        parts += ["### Over the suite", "", _md_table(
            ["algo", "environments", "IQM score [95 % CI]", "P(> best)"],
            [[s["algo"], str(len(s["envs"])), f"{_f(s['iqm'], 2)} [{_f(s['ci'][0], 2)}, {_f(s['ci'][1], 2)}]",
              _f(s["prob_improvement"], 2)] for s in results["suite"]]), ""]
    parts += ["## Baselines", "", _md_table(*_baseline_rows(results)), ""]
    for env_id, header, rows in _sections(results, out):
        parts += [f"## {env_id}", "", "Medians [Q1, Q3] over the evaluation episodes (the algorithms' episodes of "
                  "every seed pooled); see each trial's report for the per-metric tables.", "",
                  _md_table(header, rows), ""]
    parts += ["## Trials", "", _md_table(*_trial_rows(results)), ""]
    if figures:
        parts += ["## Figures", ""]
        titles = {"learning_curves": "Learning curves", "performance_profile": "Performance profile"}
        for name in figures:
            parts += [f"### {titles.get(name, name)}", "", f"![{name}](figures/{name}.png)", ""]
    return "\n".join(parts) + "\n"


def render_benchmark_html(results: Mapping[str, Any], out: Path, figures: Mapping[str, bytes]) -> str:
    """The self-contained HTML report (figures embedded as base64 PNG)."""
    import base64
    import html

    from agents.report import _CSS, _html_table

    meta = results["metadata"]
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>Suite benchmark</title>",
             f"<style>{_CSS}</style></head><body><h1>Suite benchmark</h1><ul>",
             f"<li><b>command</b>: <code>{html.escape(meta['command'])}</code></li>",
             f"<li><b>seeds</b>: {html.escape(', '.join(map(str, meta['seeds'])))}; <b>evaluation</b>: "
             f"{meta['episodes']} episodes from seed {meta['eval_seeds'][0]}; <b>evaluation curves</b>: "
             f"{html.escape(_curve_text(meta))}</li>",
             f"<li><b>created</b>: {html.escape(meta['created'])}</li></ul>",
             "<h2>Suite</h2>", _html_table(*_suite_table(results)), f"<p>{html.escape(_NOTES)}</p>",
             "<h2>Baselines</h2>", _html_table(*_baseline_rows(results))]
    for env_id, header, rows in _sections(results, out):
        parts += [f"<h2>{html.escape(env_id)}</h2>", _html_table(header, rows)]
    parts += ["<h2>Trials</h2>", _html_table(*_trial_rows(results))]
    for name, png in figures.items():
        parts += [f"<h2>{html.escape(name.replace('_', ' ').capitalize())}</h2>",
                  f"<img alt='{html.escape(name)}' src='data:image/png;base64,{base64.b64encode(png).decode()}'>"]
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


@contextlib.contextmanager
def _sigint_held() -> Iterator[None]:
    """SIGINT is blocked inside (delivered after): the swap of the report files is not cut in the middle."""
    can = hasattr(signal, "pthread_sigmask")
    if can:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        if can:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


REPORT_FILES = ("results.json", "report.md", "report.html")


def write_benchmark_report(results: Mapping[str, Any], out: str | Path) -> Path:
    """Write results.json, report.md, report.html and figures/ into ``out``: everything is written into a staging
    folder first, then swapped in with ``os.replace`` while SIGINT is held off, so an interrupted run leaves the
    previous report or none."""
    from agents.report import dump_results

    out = Path(out)
    figures = {"learning_curves": _curve_figure(results)}
    prof = _profile_figure(results)
    if prof is not None:
        figures["performance_profile"] = prof
    staging = Path(tempfile.mkdtemp(prefix=".report.staging-", dir=out))
    try:
        (staging / "figures").mkdir()
        for name, png in figures.items():
            (staging / "figures" / f"{name}.png").write_bytes(png)
        texts = {"results.json": dump_results(dict(results)),
                 "report.md": render_benchmark_markdown(results, out, list(figures)),
                 "report.html": render_benchmark_html(results, out, figures)}
        for name, text in texts.items():
            with open(staging / name, "w", encoding="utf-8") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
        with _sigint_held():
            old = staging / ".old-figures"
            if (out / "figures").exists():
                os.replace(out / "figures", old)
            os.replace(staging / "figures", out / "figures")
            for name in REPORT_FILES:
                os.replace(staging / name, out / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out


# ---------------------------------------------------------------------------------------------------- command line
def build_parser(prog: str = "vsenvs benchmark") -> argparse.ArgumentParser:
    """The parser generated from :class:`BenchmarkArgs`."""
    parser = argparse.ArgumentParser(
        prog=prog, description="The suite benchmark: environment x algorithm x seed trials (train with the code of "
                               "train.py, evaluate on shared seeds) against every environment's analytic baselines, "
                               "serially or on Ray, resumable; IQM of baseline-normalised scores with 95 %% "
                               "bootstrap intervals (rliable). Writes DIR/results.json, report.md and report.html.")
    add_dataclass_arguments(parser, BenchmarkArgs)
    return parser


def _summary(results: Mapping[str, Any]) -> str:
    from agents.report import _md_table

    return _md_table(*_suite_table(results))


def main(argv: Sequence[str] | None = None, prog: str = "vsenvs benchmark") -> int:
    """Entry point of ``vsenvs benchmark``: invalid arguments exit with status 2 before anything runs."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(prog)
    ns = parser.parse_args(argv)
    started = time.time()
    try:
        args = dataclass_from_namespace(BenchmarkArgs, ns)
        results = run_benchmark(args, command=shlex.join([*prog.split(), *argv]))
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    except KeyboardInterrupt:
        print("\ninterrupted; continue with --resume (and the same --out)", file=sys.stderr)
        return 130
    print(_summary(results))
    out = Path(results["metadata"]["out"])
    print(f"report: {out / 'report.md'}, {out / 'report.html'}, {out / 'results.json'}")
    print(f"wall time: {time.time() - started:.0f} s")
    return 0

