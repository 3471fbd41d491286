"""The environments as ap_gym active-perception environments (the optional extra ``vsenvs[ap]``).

ap_gym (the ``ap-gym`` package) defines the interface of active-perception learning: the action is an
``ActivePerceptionActionSpace`` of the motion and a prediction, the environment declares its ``loss_fn`` and
``prediction_target_space``, and ``info["prediction"]["target"]`` carries the value a step's prediction is scored
against. The environments' agent-estimation mode (``estimator="agent"``, :mod:`vsenvs.envs.prediction`) has that
layout; :class:`ActivePerceptionAdapter` declares it to ap_gym, so that ``ap_gym.ensure_active_perception_env``
returns the environment's own loss and target space (not ap_gym's pseudo wrapper of plain environments), and
ap_gym's log and vector wrappers run over it.

Importing this module registers, for every registered id with an estimated quantity (``EnvSpec.predicts``), the id
``vsenvs-ap/<Name>-v<N>``: the environment with ``estimator="agent"`` in the adapter, with the same time limit::

    import ap_gym, vsenvs.ap
    env = ap_gym.ActiveRegressionLogWrapper(ap_gym.make("vsenvs-ap/PointDepth-v0", robot="free"))

The loss is the environment's estimation cost (``w_e min(e, 2)``, e its own error measure), so ap_gym's
``reward = base_reward - loss`` is the environment's own reward.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

try:
    import ap_gym
except ImportError as exc:  # pragma: no cover - the message is the point
    raise ImportError("vsenvs.ap needs ap-gym: pip install 'vsenvs[ap]'") from exc

from vsenvs.envs.prediction import PredictionLoss
from vsenvs.registry import ENVS, EnvSpec
from vsenvs.wrappers import predicts

__all__ = ["ActivePerceptionAdapter", "EstimationLoss", "AP_NAMESPACE", "ap_id", "register_ap_envs"]

#: the namespace of the ap_gym registrations (``vsenvs-ap/PointDepth-v0``).
AP_NAMESPACE = "vsenvs-ap"


class EstimationLoss(ap_gym.LossFn):
    """An environment's :class:`vsenvs.envs.prediction.PredictionLoss` as an ap_gym ``LossFn`` (numpy), with the
    estimation error as its metric (``info["prediction"]["metrics"]``)."""

    def __init__(self, loss: PredictionLoss) -> None:
        super().__init__()
        self._loss = loss

    def numpy(self, prediction: np.ndarray, target: np.ndarray, batch_shape: tuple[int, ...] = (),
              rng: np.random.Generator | None = None) -> np.ndarray:
        return self._loss(prediction, target, batch_shape)

    def numpy_loss_and_metrics(self, prediction: np.ndarray, target: np.ndarray, batch_shape: tuple[int, ...] = (),
                               rng: np.random.Generator | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        return (self._loss(prediction, target, batch_shape),
                {"estimation_error": self._loss.errors(prediction, target, batch_shape)})

    def _lower_bound(self) -> float:
        return 0.0


class ActivePerceptionAdapter(ap_gym.BaseActivePerceptionEnv, gym.Wrapper):
    """An environment made with ``estimator="agent"`` as an ap_gym ``BaseActivePerceptionEnv``: the action space an
    ``ActivePerceptionActionSpace`` of the environment's motion and prediction spaces, its ``loss_fn``
    (:class:`EstimationLoss`) and ``prediction_target_space``. Steps and infos are the environment's own.

    Raises:
        ValueError: ``env`` is not in the agent-estimation mode.
    """

    def __init__(self, env: gym.Env) -> None:
        if not predicts(env):
            raise ValueError("ActivePerceptionAdapter needs an environment made with estimator='agent', got action "
                             f"space {env.action_space}")
        gym.Wrapper.__init__(self, env)
        base = env.unwrapped
        self.action_space = ap_gym.ActivePerceptionActionSpace(base.action_space["action"],
                                                               base.action_space["prediction"])
        self.prediction_target_space = base.prediction_target_space
        self.loss_fn = EstimationLoss(base.loss_fn)

    def step(self, action: Any):
        return self.env.step({"action": action["action"], "prediction": action["prediction"]})


def ap_id(spec: EnvSpec) -> str:
    """The ap_gym registration of ``spec``: ``vsenvs-ap/<Name>-v<N>``."""
    return f"{AP_NAMESPACE}/{spec.id.split('/', 1)[1]}"


def _creator(spec: EnvSpec):
    def make(**kwargs: Any) -> ActivePerceptionAdapter:
        from gymnasium.envs.registration import load_env_creator

        if kwargs.get("estimator", "agent") != "agent":
            raise ValueError(f"{ap_id(spec)} is {spec.id} with estimator='agent'; got estimator="
                             f"{kwargs['estimator']!r}")
        kwargs = {**spec.kwargs, **kwargs, "estimator": "agent"}
        return ActivePerceptionAdapter(load_env_creator(spec.entry_point)(**kwargs))

    return make


def register_ap_envs() -> tuple[str, ...]:
    """Register ``vsenvs-ap/<Name>-v<N>`` for every id with an estimated quantity (once; returns the ids)."""
    ids = []
    for spec in ENVS:
        if not spec.predicts:
            continue
        env_id = ap_id(spec)
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=_creator(spec), max_episode_steps=spec.max_episode_steps)
        ids.append(env_id)
    return tuple(ids)


AP_IDS: tuple[str, ...] = register_ap_envs()
