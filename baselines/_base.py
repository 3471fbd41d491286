"""The common part of every baseline policy: the stable-baselines3-compatible ``predict``, environment support
checks, reading ``info`` and turning a camera twist into an action.

A baseline computes a camera twist ``u = (v, w)`` (camera frame, linear first, m/s and rad/s) from the step's
``info``; :meth:`BaselinePolicy.predict` saturates it uniformly to the environment's bounds
(:func:`baselines.laws.saturate_twist`) and maps it with ``env.unwrapped.twist_to_action``. On an eye-to-hand
environment (kind ``"eye-to-hand"``: a fixed camera, the action an end-effector twist) the camera twist is first
mapped to the end-effector twist ``-cVe^-1 u`` (:func:`baselines.laws.eye_to_hand_twist`, ``info["cVe"]``).
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from baselines.laws import eye_to_hand_twist, saturate_twist
from baselines.spec import format_spec
from vsenvs._checks import check_choice
from vsenvs.registry import ids_of_kind
from vsenvs.wrappers import FlatPrediction, predicts

__all__ = [
    "choice",
    "ESTIMATION_ENVS",
    "REACH_ENVS",
    "VI_ENVS",
    "ALL_ENVS",
    "BaselinePolicy",
    "env_family",
    "env_id_of",
    "family_of_id",
]

# Read from the environment registry (each environment declares its kind there).
ESTIMATION_ENVS: tuple[str, ...] = ids_of_kind("estimation")
REACH_ENVS: tuple[str, ...] = ids_of_kind("reach")
VI_ENVS: tuple[str, ...] = ids_of_kind("visual-inertial")
ALL_ENVS: tuple[str, ...] = ids_of_kind()


def choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """``check_choice`` for string options, accepting the booleans a spec string makes of ``true``/``false``
    (``"ibvs:depth=true"`` gives ``depth=True``, which means the choice ``"true"``)."""
    if isinstance(value, bool) and str(value).lower() in choices:
        return str(value).lower()
    return str(check_choice(name, value, choices))


def family_of_id(env_id: str) -> str:
    """``"vsenvs/IBVSReach-v0"`` -> ``"IBVSReach"`` (namespace and version dropped)."""
    name = str(env_id).split("/")[-1]
    base, sep, version = name.rpartition("-v")
    return base if sep and version.isdigit() else name


def env_id_of(env: Any) -> str | None:
    """The registered id of an environment (``env.spec.id`` or that of ``env.unwrapped``), or None."""
    for candidate in (env, getattr(env, "unwrapped", None)):
        spec = getattr(candidate, "spec", None)
        if spec is not None and getattr(spec, "id", None):
            return str(spec.id)
    return None


def env_family(env: Any) -> str:
    """The family name of an environment: from its registered id, else its class name without ``Env``."""
    env_id = env_id_of(env)
    if env_id is not None:
        return family_of_id(env_id)
    name = type(getattr(env, "unwrapped", env)).__name__
    return name[:-3] if name.endswith("Env") else name


class BaselinePolicy:
    """Base class: an analytic controller with the ``predict`` signature of a stable-baselines3 model.

    Attributes:
        name: the registry name (``make_baseline(name, ...)``).
        kinds: the kinds of environment (``vsenvs.registry.KINDS``) the law applies to.
        supported_envs: ids of the environments of those kinds (derived from the registry).
        oracle: True when the policy reads ground truth from ``info`` (reports label such baselines as oracles).
        kwargs: the arguments it was made with (for :attr:`spec`).
        env: the environment it acts on; ``base = env.unwrapped``.
    """

    name: ClassVar[str] = ""
    kinds: ClassVar[tuple[str, ...]] = ()
    supported_envs: ClassVar[tuple[str, ...]] = ()
    needs_info: ClassVar[bool] = True

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.supported_envs = ids_of_kind(*cls.kinds) if cls.kinds else ()

    def __init__(self, env: Any, **kwargs: Any) -> None:
        family = env_family(env)
        supported = {family_of_id(e) for e in self.supported_envs}
        if family not in supported:
            raise ValueError(
                f"baseline {self.name!r} does not support the environment {env_id_of(env) or family!r}; "
                f"it supports {', '.join(self.supported_envs)}"
            )
        self.env = env
        self.base = env.unwrapped
        #: with estimator="agent": the FlatPrediction wrapper the actions go through (None: a Dict action space)
        self._flat = _flat_wrapper(env)
        self._dict_action = self._flat is None and predicts(env)
        self.kwargs = dict(kwargs)
        #: the environment's camera is fixed and observes the end effector (kind "eye-to-hand"): :meth:`action` maps
        #: the law's camera twist to the end-effector twist (:func:`baselines.laws.eye_to_hand_twist`)
        self._eye_to_hand = family in {family_of_id(e) for e in ids_of_kind("eye-to-hand")}
        self.oracle = False
        self._last_time: float | None = None

    @classmethod
    def non_default(cls, values: Mapping[str, Any]) -> dict[str, Any]:
        """The constructor arguments in ``values`` (e.g. ``locals()``) that differ from their defaults, in
        signature order: what :attr:`spec` records."""
        out = {}
        for name, param in inspect.signature(cls.__init__).parameters.items():
            if name in ("self", "env") or name not in values:
                continue
            value = values[name]
            default = param.default
            same = default is not inspect.Parameter.empty and type(value) is type(default) and value == default
            if not same:
                out[name] = value
        return out

    @classmethod
    def arguments(cls) -> tuple[str, ...]:
        """Names of the keyword arguments the baseline accepts."""
        return tuple(n for n in inspect.signature(cls.__init__).parameters if n not in ("self", "env"))

    # ------------------------------------------------------------------ public API
    @property
    def spec(self) -> str:
        """The spec string that rebuilds this policy (``make_baseline(policy.spec, env)``)."""
        return format_spec(self.name, self.kwargs)

    def reset(self, seed: int | None = None) -> None:
        """Forget the internal state (start of an episode). ``seed`` matters only for stochastic baselines."""
        self._last_time = None
        self._reset_state()

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True,
                info: Mapping[str, Any] | Sequence[Mapping[str, Any]] | None = None) -> tuple[np.ndarray, Any]:
        """Action for the current step, as ``stable_baselines3`` models return it.

        Args:
            observation: the environment's observation (unused by the analytic laws, which read ``info``).
            state: recurrent state; returned unchanged.
            episode_start: when truthy, the internal state is reset first (SB3's recurrent convention).
            deterministic: accepted for compatibility; the laws are deterministic (``random`` draws regardless).
            info: the ``info`` dict of the last ``reset``/``step`` (or a one-element list of them, as a VecEnv
                returns); required by every baseline except ``random``.

        Returns:
            ``(action, state)``; action is float32 (6,) in [-1, 1] (or (1, 6) when ``info`` was a one-element list).
        """
        batched = isinstance(info, (list, tuple))
        if batched:
            if len(info) != 1:
                raise ValueError(f"info must be one dict (or a list of one), got a list of {len(info)}; "
                                 "a baseline drives a single environment")
            info = info[0]
        if info is None and self.needs_info:
            raise ValueError(f"baseline {self.name!r} needs the step's info dict: call predict(obs, info=info)")
        if info is not None and not isinstance(info, Mapping):
            raise ValueError(f"info must be a dict, got {type(info).__name__}")
        if episode_start is not None and bool(np.any(episode_start)):
            self.reset()
        if info is not None:
            t = float(info.get("time", 0.0))
            if self._last_time is not None and t < self._last_time - 1e-12:
                self.reset()  # a new episode began without reset()
            if self._last_time is None or t <= 0.0:
                self._reset_state()
            self._last_time = t
        action = np.asarray(self.action(info or {}), dtype=np.float32)
        if self._flat is not None or self._dict_action:  # estimator="agent": the motion and a prediction
            prediction = np.asarray(self.prediction(info or {}), dtype=np.float64)
            if self._flat is not None:
                action = self._flat.flatten(action, prediction)
            else:
                space = self.env.action_space["prediction"]
                return {"action": action, "prediction": np.clip(prediction, space.low, space.high).astype(
                    np.float32)}, state
        return (action[None, :] if batched else action), state

    def prediction(self, info: Mapping[str, Any]) -> np.ndarray:
        """With ``estimator="agent"``, the prediction that goes with the law's motion: the analytic observer's
        estimate at the end of the last step, ``info["observer_estimate"]`` (the observer's row of the agent mode;
        :mod:`vsenvs.envs.prediction`). A learned estimator overrides this."""
        return self._read(info, "observer_estimate")

    def action(self, info: Mapping[str, Any]) -> np.ndarray:
        """The action of this step: the law's :meth:`twist`, checked, saturated uniformly to the environment's
        bounds and mapped by ``env.unwrapped.twist_to_action``. Environments whose actions are not camera twists
        (a wheeled base) have baselines that override this.

        Raises:
            ValueError: when the law returns a twist that is not a finite (6,) vector (a bug in the law, not a
                state of the environment); the message names the law and the info's time.
        """
        u = np.asarray(self.twist(info), dtype=np.float64)
        if u.shape != (6,) or not np.all(np.isfinite(u)):
            raise ValueError(f"baseline {self.spec!r}: its law returned {u.tolist() if u.size <= 12 else u.shape} "
                             f"at t = {info.get('time')}; a twist must be a finite (6,) vector (v, w)")
        if self._eye_to_hand:  # the action is the end-effector twist (docs/maths.md#eye-to-hand)
            u = eye_to_hand_twist(self._read(info, "cVe", (6, 6)), u)
        u = saturate_twist(u, self.base.max_linear_velocity, self.base.max_angular_velocity)
        return self.base.twist_to_action(u)

    def __call__(self, observation: Any, info: Mapping[str, Any] | None = None) -> np.ndarray:
        """Shorthand for ``predict(observation, info=info)[0]``."""
        return self.predict(observation, info=info)[0]

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.spec!r}{', oracle' if self.oracle else ''})"

    # ------------------------------------------------------------------ subclass hooks
    def _reset_state(self) -> None:
        """Reset per-episode state (no-op for memoryless laws)."""

    def twist(self, info: Mapping[str, Any]) -> np.ndarray:
        """The (6,) camera twist to apply, before saturation."""
        raise NotImplementedError

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _read(info: Mapping[str, Any], key: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        if key not in info:
            raise ValueError(f"info has no {key!r}: this baseline needs it (got keys {sorted(info)})")
        arr = np.asarray(info[key], dtype=np.float64)
        if shape is not None and arr.shape != shape:
            raise ValueError(f"info[{key!r}] must have shape {shape}, got {arr.shape}")
        return arr

    @property
    def dt(self) -> float:
        return float(self.base.dt)

    @property
    def max_linear_velocity(self) -> float:
        return float(self.base.max_linear_velocity)

    @property
    def max_angular_velocity(self) -> float:
        return float(self.base.max_angular_velocity)


def _flat_wrapper(env: Any) -> FlatPrediction | None:
    """The :class:`vsenvs.wrappers.FlatPrediction` in ``env``'s wrapper chain, or None."""
    while env is not None:
        if isinstance(env, FlatPrediction):
            return env
        env = getattr(env, "env", None)
    return None


def finish_episode(env: Any, policy: BaselinePolicy, observation: Any,
                   info: Mapping[str, Any]) -> tuple[dict[str, Any], int]:
    """Drive ``env`` with ``policy`` from the current step (``observation`` and ``info`` of the last reset or step)
    until the episode is terminated or truncated; returns the last info and the number of steps taken."""
    steps = 0
    while True:
        observation, _, terminated, truncated, info = env.step(policy.predict(observation, info=info)[0])
        steps += 1
        if terminated or truncated:
            return info, steps


def play_episode(env: Any, policy: BaselinePolicy, seed: int) -> tuple[dict[str, Any], int]:
    """One whole episode of ``policy`` from ``env.reset(seed=seed)`` (the policy reset with the same seed, which
    only a stochastic baseline uses): the last info and the number of steps (:func:`finish_episode`)."""
    observation, info = env.reset(seed=seed)
    policy.reset(seed=seed)
    return finish_episode(env, policy, observation, info)

