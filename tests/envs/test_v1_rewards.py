"""The success-aligned rewards of the -v1 ids (docs/environments.md, "v1 rewards").

On every v1 environment, from seeded starts where the environment's best law succeeds, its episode returns more than
the episodes from the same start driven by the same law detuned to stop at about twice the success tolerance, by a
policy that loses the target (or, on ActiveSLAM, hits a post) on purpose, and by ``random``; every step's reward
obeys the bound of the construction (non-terminal steps in ``[-c, 0]``, the success credit ``c (T + 1)``, a failure
charged the skipped steps). The default run uses one or two seeds per environment, the free camera where the
dynamics do not matter and, on the two rendering environments, a smaller image; the slow test more seeds with the
defaults.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from baselines import make_baseline
from vsenvs.envs.base import success_credit
from vsenvs.envs.visual_inertial import ROTATION_SCALE_DEG
from vsenvs.registry import env_spec, ids_of_version

#: The best analytic law of each environment (by success on its default starts).
LAW = {"PointDepth": "active-sfm", "SphereRadius": "active-sfm", "CylinderRadius": "active-sfm",
       "PlaneStructure": "active-sfm", "IBVSReach": "pbvs:pose=estimated", "ActiveIBVS": "ibvs-active",
       "VisualInertialCalib": "vi-excitation", "MobileServo": "mobile-ibvs:depth=true", "DenseDepth": "active-dense",
       "ActiveSLAM": "go-to-goal", "PhotometricServo": "photometric-vs",
       "IBVSTrack": "ibvs-feedforward:depth=true,velocity=true", "EyeToHandReach": "pbvs:pose=estimated"}

#: How far an episode is from success, in tolerances (< 1 on every condition the success needs: success once held).
PROGRESS: dict[str, Callable[[Any, dict], float]] = {
    "reach": lambda env, info: info["task_error"] / env.task_tolerance,
    "eye-to-hand": lambda env, info: info["task_error"] / env.task_tolerance,
    "mobile-servo": lambda env, info: info["task_error"] / env.task_tolerance,
    "slam": lambda env, info: info["task_error"] / env.goal_tolerance,
    "photometric": lambda env, info: max(info["pose_error"][0] / env.success_translation,
                                         info["pose_error"][1] / env.success_rotation_deg),
    # the camera-to-IMU rotation, the error that needs the motion: the biases keep converging at rest (measured:
    # stopped at 2x on every error, the law still succeeded 30 steps later)
    "visual-inertial": lambda env, info: info["rotation_error_deg"] / ROTATION_SCALE_DEG / env.estimation_tolerance,
}


def progress(env: Any, info: dict) -> float:
    kind = env_spec(env.spec.id).kind
    if kind in PROGRESS:
        ratio = PROGRESS[kind](env.unwrapped, info)
        if kind == "reach" and env.unwrapped.success_needs_estimate:  # ActiveIBVS: both conditions
            ratio = max(ratio, info["estimation_error"] / env.unwrapped.estimation_tolerance)
        return ratio
    return info["estimation_error"] / env.unwrapped.estimation_tolerance


class Detuned:
    """The law, stopped (zero action) from the first step at which every success condition is within twice its
    tolerance: it hovers there instead of finishing."""

    def __init__(self, law: Any, env: Any) -> None:
        self.law, self.env, self.stopped = law, env, False

    def reset(self, seed: int | None = None) -> None:
        self.law.reset(seed=seed)
        self.stopped = False

    def predict(self, obs: Any, info: dict) -> tuple[np.ndarray, None]:
        self.stopped = self.stopped or progress(self.env, info) < 2.0
        action = self.law.predict(obs, info=info)[0]
        return (np.zeros_like(action) if self.stopped else action), None


class LoseTarget:
    """Turns the camera (or the base) away from the target at full rate (on EyeToHandReach moves the marker out of
    the fixed camera's view); on ActiveSLAM drives into the nearest post instead (its failure is a collision)."""

    def __init__(self, env: Any) -> None:
        self.env = env

    def reset(self, seed: int | None = None) -> None:
        pass

    def predict(self, obs: Any, info: dict) -> tuple[np.ndarray, None]:
        env = self.env.unwrapped
        n = self.env.action_space.shape[0]
        if n == 6 and env_spec(self.env.spec.id).kind == "eye-to-hand":  # the marker, not the camera, moves
            return np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], dtype=np.float32), None
        if n == 6:
            return np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0], dtype=np.float32), None
        if env_spec(self.env.spec.id).kind != "slam":
            return np.array([0.0, 1.0], dtype=np.float32), None
        x, y, theta = env.robot.pose
        post = min(env.landmarks, key=lambda m: math.hypot(m[0] - x, m[1] - y))
        bearing = math.atan2(post[1] - y, post[0] - x) - theta
        bearing = math.atan2(math.sin(bearing), math.cos(bearing))
        return np.array([1.0, np.clip(3.0 * bearing, -1.0, 1.0)], dtype=np.float32), None


def episode(env: Any, policy: Any, seed: int, max_steps: int | None = None) -> dict[str, Any]:
    """One episode: its return, success, failure, steps, each step's reward and terms. ``max_steps`` cuts it
    short: every reward is <= 0 until a success, so the return of a cut episode that has not succeeded is at least
    that of the whole episode, and beating it is the stronger claim."""
    obs, info = env.reset(seed=seed)
    policy.reset(seed=seed)
    rewards, terms = [], []
    terminated = False
    while max_steps is None or len(rewards) < max_steps:
        obs, reward, terminated, truncated, info = env.step(policy.predict(obs, info=info)[0])
        rewards.append(reward)
        terms.append(dict(info["reward_terms"]))
        if terminated or truncated:
            break
    return {"return": float(sum(rewards)), "success": bool(info["is_success"]),
            "failed": bool(terminated and not info["is_success"]), "rewards": rewards, "terms": terms}


def check_bounds(env: Any, run: dict[str, Any]) -> None:
    """The construction's bounds on every step of an episode (the known answers of docs/environments.md)."""
    inner = env.unwrapped
    c, T = inner._worst_step_cost(), env_spec(env.spec.id).max_episode_steps
    failure = "collision" if "collision" in inner.reward_term_names else "visibility"
    k = len(run["rewards"])
    for step, (reward, terms) in enumerate(zip(run["rewards"], run["terms"]), start=1):
        last = step == k
        credit = terms["success"]
        assert credit == (success_credit(c, T) if last and run["success"] else 0.0)
        if last and run["failed"]:
            assert terms[failure] == -(inner.reward_weights[failure] + c * (T - step))
            continue
        rest = reward - credit
        assert -c - 1e-9 <= rest <= 0.0, (step, terms)


def cases(version_kwargs: bool) -> list:
    out = []
    for env_id in ids_of_version(1):
        spec = env_spec(env_id)
        kwargs: dict[str, Any] = {"robot": "free" if "free" in spec.robots else spec.robots[0]}
        if version_kwargs and spec.name == "PhotometricServo":
            kwargs.update(camera={"width": 128, "height": 96, "fov_y_deg": 15.7}, feature_size=(48, 64))
        if version_kwargs and spec.name == "DenseDepth":
            kwargs.update(image_size=(48, 48))
        out.append((env_id, kwargs))
    return out


#: The seeds of the default run: starts where the law succeeds and random does not (checked in the test).
SEEDS = {"ActiveIBVS": (0,), "PhotometricServo": (0,), "DenseDepth": (0,), "VisualInertialCalib": (2,)}
#: The hovering and random episodes of the costliest environments are cut at this many steps in the default run.
CUT = {"PhotometricServo": 60, "DenseDepth": 60, "VisualInertialCalib": 300}


def assert_success_dominates(env_id: str, kwargs: dict, seeds: tuple[int, ...], cut: int | None = None) -> None:
    env = gym.make(env_id, **kwargs)
    try:
        law = make_baseline(LAW[env_spec(env_id).name], env)
        for seed in seeds:
            best = episode(env, law, seed)
            assert best["success"], (env_id, seed)
            check_bounds(env, best)
            others = {"detuned": episode(env, Detuned(law, env), seed, cut),
                      "lose the target": episode(env, LoseTarget(env), seed),
                      "random": episode(env, make_baseline("random", env), seed, cut)}
            assert others["lose the target"]["failed"], env_id
            for name, run in others.items():
                check_bounds(env, run)
                assert not run["success"], (env_id, seed, name)
                assert run["return"] <= 0.0 < best["return"], (env_id, seed, name, run["return"], best["return"])
    finally:
        env.close()


@pytest.mark.parametrize("env_id, kwargs", cases(True), ids=[e.split("/")[1] for e, _ in cases(True)])
def test_the_best_laws_success_returns_more_than_hovering_failing_or_random(env_id: str, kwargs: dict) -> None:
    name = env_spec(env_id).name
    assert_success_dominates(env_id, kwargs, SEEDS.get(name, (0, 1)), CUT.get(name))


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ids_of_version(1))
def test_success_dominates_over_more_starts_with_the_defaults(env_id: str) -> None:
    spec = env_spec(env_id)
    law = make_baseline(LAW[spec.name], env := gym.make(env_id))
    rand = make_baseline("random", env)
    seeds = []
    for seed in range(40):  # the starts where the law succeeds and random does not (a success against a success
        if len(seeds) == 5:  # is ranked by speed and effort, not by this property)
            break
        if episode(env, law, seed)["success"] and not episode(env, rand, seed)["success"]:
            seeds.append(seed)
    env.close()
    assert len(seeds) == 5, (env_id, seeds)
    assert_success_dominates(env_id, {}, tuple(seeds))


def test_v0_keeps_its_rewards_where_v1_adds_the_credit_and_the_charge() -> None:
    """The same start and actions on IBVSReach-v0 and -v1: the same observations and terms except the success
    credit and the failure's skipped steps (v0: -50 flat)."""
    a, b = gym.make("vsenvs/IBVSReach-v0", robot="free"), gym.make("vsenvs/IBVSReach-v1", robot="free")
    for policy_of in (lambda env: make_baseline("pbvs:pose=estimated", env), LoseTarget):
        pa, pb = policy_of(a), policy_of(b)
        ra, rb = episode(a, pa, 3), episode(b, pb, 3)
        assert len(ra["rewards"]) == len(rb["rewards"])
        for k, (ta, tb) in enumerate(zip(ra["terms"], rb["terms"])):
            same = {n: v for n, v in tb.items() if n not in ("success", "visibility")}
            assert same == {n: v for n, v in ta.items() if n in same}
            if k < len(ra["terms"]) - 1:
                assert tb["success"] == 0.0 and ta["visibility"] == tb["visibility"] == 0.0
        if ra["success"]:
            assert rb["terms"][-1]["success"] == pytest.approx(2.21 * 251, rel=1e-12)  # c = 2 (0.1 + 1) + 0.01
        else:
            T, k = 250, len(rb["rewards"])
            assert ra["terms"][-1]["visibility"] == -50.0
            assert rb["terms"][-1]["visibility"] == pytest.approx(-(50.0 + 2.21 * (T - k)), rel=1e-12)
    a.close()
    b.close()
