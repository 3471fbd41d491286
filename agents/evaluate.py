"""The evaluation runner: trained models and baselines on the same seeded episodes, per-step records, metrics.

Episode ``i`` of every policy starts with ``env.reset(seed=seed + i)`` (and ``policy.reset(seed=seed + i)``, which
re-seeds the ``random`` baseline), so all policies face the same targets and the same initial estimates.

Per step ``k = 0 .. T`` (``k = 0`` is the state returned by ``reset``) the runner records ``info``'s ``time``,
``task_error``, ``estimation_error``, ``sigma_min``, ``visible``, the camera position (``camera_pose[:3, 3]``, world
frame, m), ``features`` and ``desired_features``, and the image points to plot (the features when they are stacked
points, else the target's image ``centroid``); per step ``k = 1 .. T`` the reward, its ``reward_terms`` and the
action (clipped to [-1, 1]). The per-episode metrics (:data:`METRICS`, :func:`episode_metrics`):

* ``return``: sum of the rewards;
* ``success``: ``info["is_success"]`` at the last step (1.0 or 0.0);
* ``task_time``: time to task convergence, the first ``t_k`` from which the task error stays below the env's
  ``task_tolerance`` until the end (NaN if it never does; NaN for estimation-only envs);
* ``estimation_time``: the same with the estimation error and ``estimation_tolerance``;
* ``final_task_error``, ``final_estimation_error``: the errors at the last step;
* ``task_error_integral``, ``estimation_error_integral``: ``sum_{k=1..T} e_k dt`` (error x s);
* ``path_length``: ``sum_k |p_k - p_{k-1}|`` of the camera position (m);
* ``control_effort``: ``sum_{k=1..T} |a_k|^2 dt`` with the normalized action ``a`` in [-1, 1]^6 (s);
* ``visibility_loss``: fraction of the steps ``k = 1..T`` with ``visible`` false;
* ``length``: the number of steps ``T``.

An environment has a task when its ``desired_features`` are not empty; otherwise the task metrics are NaN.
"""

from __future__ import annotations

import math
import shlex
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.envs import check_env_id, make_env
from agents.policies import EvalPolicy, PolicySpec, load_policy, parse_policy_spec
from agents.provenance import provenance, versions
from vsenvs._checks import check_int

__all__ = [
    "METRICS",
    "Metric",
    "EpisodeRecord",
    "point_features",
    "convergence_time",
    "error_integral",
    "path_length",
    "episode_metrics",
    "run_episode",
    "representative_episode",
    "prepare_policies",
    "evaluate",
    "versions",
    "RESULTS_SCHEMA",
]

RESULTS_SCHEMA = "vsenvs-evaluation/1"


@dataclass(frozen=True)
class Metric:
    """One per-episode metric: key, title, unit, kind (``"value"``, ``"time"``: NaN means never, ``"rate"``: a
    boolean averaged), whether it needs a task, and whether lower is better."""

    key: str
    title: str
    unit: str
    kind: str = "value"
    task: bool = False
    lower_is_better: bool = True


METRICS: tuple[Metric, ...] = (
    Metric("success", "success rate", "", kind="rate", lower_is_better=False),
    Metric("estimation_time", "time to estimation convergence", "s", kind="time"),
    Metric("task_time", "time to task convergence", "s", kind="time", task=True),
    Metric("estimation_error_integral", "integral of the estimation error", "s"),
    Metric("task_error_integral", "integral of the task error", "s", task=True),
    Metric("final_estimation_error", "final estimation error", ""),
    Metric("final_task_error", "final task error", "", task=True),
    Metric("return", "return", "", lower_is_better=False),
    Metric("path_length", "camera path length", "m"),
    Metric("control_effort", "control effort", "s"),
    Metric("visibility_loss", "visibility loss (fraction of steps)", ""),
    Metric("length", "episode length", "steps"),
)


def point_features(info: Mapping[str, Any], key: str = "features") -> np.ndarray | None:
    """(N, 2) normalized image points of ``info[key]`` when the env's features are N stacked points (x1, y1, ...),
    recognised by ``len(features) == 2 * len(info["depths"])``; None otherwise (spheres, cylinders, ...). An env
    whose features are not image points but are computed from some (MobileServo: s = (x, log(Z/Z*))) gives them as
    ``info["image_points"]`` and ``info["desired_image_points"]``, used instead."""
    alias = {"features": "image_points", "desired_features": "desired_image_points"}.get(key)
    if alias is not None and alias in info:
        points = np.asarray(info[alias], dtype=np.float64).reshape(-1)
        return points.reshape(-1, 2) if points.size and points.size % 2 == 0 else None
    s = np.asarray(info.get(key, ()), dtype=np.float64).reshape(-1)
    n = np.asarray(info.get("depths", ()), dtype=np.float64).reshape(-1).size
    if s.size == 0 or n == 0 or s.size != 2 * n:
        return None
    return s.reshape(n, 2)


@dataclass
class EpisodeRecord:
    """The per-step record of one episode (lists; index 0 is the reset state, see the module docstring)."""

    seed: int
    time: list[float] = field(default_factory=list)
    task_error: list[float] = field(default_factory=list)
    estimation_error: list[float] = field(default_factory=list)
    sigma_min: list[float] = field(default_factory=list)
    visible: list[bool] = field(default_factory=list)
    camera_position: list[list[float]] = field(default_factory=list)
    features: list[list[float]] = field(default_factory=list)
    desired_features: list[float] = field(default_factory=list)
    image_points: list[list[float]] = field(default_factory=list)
    image_points_kind: str = "features"
    reward: list[float] = field(default_factory=list)
    reward_terms: list[dict[str, float]] = field(default_factory=list)
    action: list[list[float]] = field(default_factory=list)
    success: bool = False

    def observe(self, info: Mapping[str, Any]) -> None:
        """Append the step's ``info`` fields."""
        self.time.append(float(info.get("time", len(self.time))))
        self.task_error.append(float(info.get("task_error", 0.0)))
        self.estimation_error.append(float(info.get("estimation_error", math.nan)))
        self.sigma_min.append(float(info.get("sigma_min", math.nan)))
        self.visible.append(bool(info.get("visible", True)))
        pose = np.asarray(info.get("camera_pose", np.full((4, 4), np.nan)), dtype=np.float64)
        self.camera_position.append(pose[:3, 3].tolist())
        self.features.append(np.asarray(info.get("features", ()), dtype=np.float64).reshape(-1).tolist())
        if not self.desired_features:
            self.desired_features = np.asarray(info.get("desired_features", ()), dtype=np.float64).reshape(-1).tolist()
        points = point_features(info)
        if points is None:
            self.image_points_kind = "centroid"
            points = np.asarray(info.get("centroid", (np.nan, np.nan)), dtype=np.float64).reshape(1, 2)
        self.image_points.append(points.reshape(-1).tolist())
        self.success = bool(info.get("is_success", False))


def convergence_time(times: Sequence[float], errors: Sequence[float], tolerance: float) -> float:
    """The first ``times[k]`` from which ``errors[j] < tolerance`` for every ``j >= k`` (NaN if the last error is not
    below the tolerance; non-finite errors count as not below)."""
    e = np.asarray(errors, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    if e.size == 0:
        return math.nan
    with np.errstate(invalid="ignore"):
        below = np.isfinite(e) & (e < tolerance)
    if not below[-1]:
        return math.nan
    above = np.flatnonzero(~below)
    k = 0 if above.size == 0 else int(above[-1]) + 1
    return float(t[k])


def error_integral(errors: Sequence[float], dt: float) -> float:
    """``sum_{k=1..T} e_k dt`` of a series whose index 0 is the reset state (rectangle rule, s x error)."""
    e = np.asarray(errors, dtype=np.float64)
    return float(np.sum(e[1:]) * dt)


def path_length(positions: Sequence[Sequence[float]]) -> float:
    """Length (m) of the polyline through the (T+1, 3) positions."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(p) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def episode_metrics(record: EpisodeRecord, dt: float, task_tolerance: float, estimation_tolerance: float,
                    has_task: bool) -> dict[str, float]:
    """The metrics of :data:`METRICS` for one episode (module docstring); ``success`` is 0.0 or 1.0."""
    nan = math.nan
    # (T, n): n = 6 for a camera twist, 2 for a wheeled base's (v, w)
    actions = np.asarray(record.action, dtype=np.float64).reshape(len(record.action), -1) if record.action \
        else np.zeros((0, 6))
    visible = np.asarray(record.visible[1:], dtype=bool)
    return {
        "return": float(np.sum(record.reward)),
        "success": 1.0 if record.success else 0.0,
        "task_time": convergence_time(record.time, record.task_error, task_tolerance) if has_task else nan,
        "estimation_time": convergence_time(record.time, record.estimation_error, estimation_tolerance),
        "final_task_error": float(record.task_error[-1]) if has_task else nan,
        "final_estimation_error": float(record.estimation_error[-1]),
        "task_error_integral": error_integral(record.task_error, dt) if has_task else nan,
        "estimation_error_integral": error_integral(record.estimation_error, dt),
        "path_length": path_length(record.camera_position),
        "control_effort": float(np.sum(actions * actions) * dt),
        "visibility_loss": float(np.mean(~visible)) if visible.size else 0.0,
        "length": float(len(record.reward)),
    }


def run_episode(env: Any, policy: EvalPolicy, seed: int, max_steps: int | None = None,
                on_step: Callable[[Any, dict[str, Any], np.ndarray | None], None] | None = None) -> EpisodeRecord:
    """Play one episode from ``env.reset(seed=seed)`` until terminated or truncated (or ``max_steps``).

    ``on_step(observation, info, action)`` is called after the reset (action None) and after every step.
    """
    record = EpisodeRecord(seed=int(seed))
    obs, info = env.reset(seed=int(seed))
    policy.reset(seed=int(seed))
    record.observe(info)
    if on_step is not None:
        on_step(obs, info, None)
    steps = 0
    while max_steps is None or steps < max_steps:
        action = np.clip(np.asarray(policy.act(obs, info), dtype=np.float32).reshape(-1), -1.0, 1.0)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        record.observe(info)
        record.reward.append(float(reward))
        record.reward_terms.append({str(k): float(v) for k, v in dict(info.get("reward_terms", {})).items()})
        record.action.append(action.astype(np.float64).tolist())
        if on_step is not None:
            on_step(obs, info, action)
        if terminated or truncated:
            break
    return record


def representative_episode(returns: Sequence[float]) -> int:
    """Index of the median-return episode (the lower middle one for an even count; ties by index)."""
    r = np.asarray(returns, dtype=np.float64)
    order = sorted(range(len(r)), key=lambda i: (r[i] if np.isfinite(r[i]) else -np.inf, i))
    return int(order[(len(order) - 1) // 2])


def prepare_policies(env: Any, policies: Sequence[str | PolicySpec],
                     labels: Sequence[str | None] | None = None) -> list[EvalPolicy]:
    """Parse and build every policy on ``env`` (ValueError on the first problem, before any episode runs).

    Labels (given, or the specs) must be unique.
    """
    specs = [parse_policy_spec(p) if isinstance(p, str) else p for p in policies]
    if not specs:
        raise ValueError("policies must name at least one policy (a baseline or '<algo>:<model.zip>')")
    labels = list(labels) if labels is not None else [None] * len(specs)
    if len(labels) != len(specs):
        raise ValueError(f"labels must give one label per policy ({len(specs)}), got {len(labels)}")
    built = [load_policy(s, env, label=lab) for s, lab in zip(specs, labels)]
    seen: set[str] = set()
    for p in built:
        if p.label in seen:
            raise ValueError(f"policies must be distinct; {p.label!r} is given twice")
        seen.add(p.label)
    return built


def _round(values: Sequence[float] | Sequence[Sequence[float]], digits: int = 7) -> Any:
    arr = np.asarray(values, dtype=np.float64)
    return np.vectorize(lambda x: float(f"{x:.{digits}g}"), otypes=[float])(arr).tolist() if arr.size else arr.tolist()


def evaluate(env_id: str, policies: Sequence[str | PolicySpec], episodes: int = 20, seed: int = 0,
             env_kwargs: Mapping[str, Any] | None = None, labels: Sequence[str | None] | None = None,
             progress: bool = True, command: str | None = None, metadata: Mapping[str, Any] | None = None
             ) -> dict[str, Any]:
    """Run every policy on episodes ``seed + i`` (``i < episodes``) and return the results dict (results.json).

    Args:
        env_id: one of :data:`vsenvs.ENV_IDS`.
        policies: specs (module :mod:`agents.policies`) or parsed :class:`PolicySpec`.
        episodes: number of episodes per policy (>= 1).
        seed: seed of episode 0.
        env_kwargs: keyword arguments of ``gym.make``; the same for every policy.
        labels: optional display labels, one per policy (None keeps the spec).
        progress: show a progress bar over the episodes (tqdm, on stderr).
        command: the command line stored in the metadata (default: ``sys.argv``).
        metadata: extra metadata entries (e.g. the training run).

    Returns:
        ``{"schema", "metadata", "policies", "episodes", "series"}``: metadata (env id, kwargs, seeds, dt, tolerances,
        versions, command, ...), per-episode metrics, and per policy the per-step series of every episode (time,
        errors, sigma_min, visible) plus the features, desired features and camera path of the representative
        (median-return) episode.

    Raises:
        ValueError: a bad env id, env kwarg, policy spec, missing model file, or ``episodes < 1``, before any
            episode runs.
    """
    check_int("episodes", episodes, minimum=1)
    check_int("seed", seed, minimum=0)
    check_env_id(env_id)
    env_kwargs = dict(env_kwargs or {})
    seeds = [int(seed) + i for i in range(int(episodes))]
    env = make_env(env_id, env_kwargs)
    try:
        built = prepare_policies(env, policies, labels)
    except BaseException:
        env.close()
        raise
    base = env.unwrapped
    dt = float(base.dt)
    task_tol = float(getattr(base, "task_tolerance", math.nan))
    est_tol = float(getattr(base, "estimation_tolerance", math.nan))
    camera = getattr(base, "camera", None)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(built) * len(seeds), desc="episodes", unit="ep", file=sys.stderr, leave=False)
    rows: list[dict[str, Any]] = []
    series: dict[str, Any] = {}
    has_task = False
    started = time.time()
    try:
        for policy in built:
            records = []
            for s in seeds:
                if bar is not None:
                    bar.set_postfix_str(policy.label[:40])
                record = run_episode(env, policy, s)
                records.append(record)
                has_task = has_task or len(record.desired_features) > 0
                if bar is not None:
                    bar.update(1)
            metrics = [episode_metrics(r, dt, task_tol, est_tol, len(r.desired_features) > 0) for r in records]
            for i, (r, m) in enumerate(zip(records, metrics)):
                terms: dict[str, float] = {}
                for step_terms in r.reward_terms:
                    for k, v in step_terms.items():
                        terms[k] = terms.get(k, 0.0) + v
                rows.append({"policy": policy.label, "episode": i, "seed": r.seed, "metrics": m,
                             "reward_terms": terms})
            rep = representative_episode([m["return"] for m in metrics])
            rec = records[rep]
            series[policy.label] = {
                "episodes": [{"time": _round(r.time), "estimation_error": _round(r.estimation_error),
                              "task_error": _round(r.task_error), "sigma_min": _round(r.sigma_min),
                              "visible": [bool(v) for v in r.visible]} for r in records],
                "representative": {"episode": rep, "seed": rec.seed, "features": _round(rec.features),
                                   "desired_features": _round(rec.desired_features),
                                   "image_points": _round(rec.image_points),
                                   "image_points_kind": rec.image_points_kind,
                                   "camera_position": _round(rec.camera_position)},
            }
    finally:
        if bar is not None:
            bar.close()
        env.close()
    meta = {
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "episodes": int(episodes),
        "seed": int(seed),
        "seeds": seeds,
        "dt": dt,
        "task_tolerance": task_tol,
        "estimation_tolerance": est_tol,
        "has_task": bool(has_task),
        "max_episode_steps": getattr(getattr(env, "spec", None), "max_episode_steps", None),
        "image_bounds": list(camera.normalized_bounds()) if camera is not None else None,
        **provenance(),
        "command": command if command is not None else shlex.join(sys.argv),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "wall_time_s": round(time.time() - started, 3),
    }
    meta.update(dict(metadata or {}))
    described = [p.describe() for p in built]
    return {"schema": RESULTS_SCHEMA, "metadata": meta, "policies": described, "episodes": rows, "series": series}
