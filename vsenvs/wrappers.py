"""Wrappers of the environments for learners that take one Box action.

:class:`FlatPrediction` turns the Dict action of the agent-estimation mode (``estimator="agent"``,
:mod:`vsenvs.envs.prediction`) into one Box, the motion first, then the prediction. ``train.py``, ``vsenvs bench`` and
``vsenvs benchmark`` wrap an environment made with ``estimator="agent"`` in it (:func:`flat_if_agent`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vsenvs._checks import check_action

__all__ = ["FlatPrediction", "flat_if_agent", "predicts"]


def predicts(env: gym.Env) -> bool:
    """Whether ``env`` (or the environment it wraps) runs with ``estimator="agent"``."""
    return getattr(getattr(env, "unwrapped", env), "estimator", "observer") == "agent"


class FlatPrediction(gym.ActionWrapper):
    """One Box action ``[motion (M,), prediction (P,)]`` for an environment with ``estimator="agent"``.

    With ``rescale=True`` (the default) the Box is ``[-1, 1]^(M + P)``: the motion's entries are the environment's
    own (already in [-1, 1]), and each prediction entry ``z`` in [-1, 1] maps affinely onto the prediction space's
    bounds, ``low + (z + 1) (high - low) / 2`` (a learner's Gaussian policy then works at the scale it is
    initialised for). With ``rescale=False`` the Box is the concatenation of the two spaces' own bounds. Flat actions
    outside the Box are clipped to it, as the environments clip their motions.

    Args:
        env: an environment made with ``estimator="agent"`` (its action space a Dict of "action" and "prediction").
        rescale: whether the prediction part is in [-1, 1] (above) or in the prediction space's own units.

    Raises:
        ValueError: ``env`` is not in the agent-estimation mode.
    """

    def __init__(self, env: gym.Env, rescale: bool = True) -> None:
        if not predicts(env):
            raise ValueError("FlatPrediction needs an environment made with estimator='agent' (a Dict action of "
                             f"'action' and 'prediction'), got action space {env.action_space}")
        super().__init__(env)
        motion, prediction = env.action_space["action"], env.action_space["prediction"]
        self.motion_size = int(motion.shape[0])
        self.prediction_size = int(prediction.shape[0])
        self.rescale = bool(rescale)
        self._low = prediction.low.astype(np.float64)
        self._span = (prediction.high.astype(np.float64) - self._low)
        if self.rescale:
            size = self.motion_size + self.prediction_size
            self.action_space = spaces.Box(-1.0, 1.0, shape=(size,), dtype=np.float32)
        else:
            self.action_space = spaces.Box(np.concatenate([motion.low, prediction.low]),
                                           np.concatenate([motion.high, prediction.high]), dtype=np.float32)

    def action(self, action: np.ndarray) -> dict[str, np.ndarray]:
        """The Dict action of a flat one (M + P,)."""
        flat = check_action(action, self.motion_size + self.prediction_size,
                            f"a motion ({self.motion_size}) then a prediction ({self.prediction_size})", finite=True)
        flat = np.clip(flat, self.action_space.low, self.action_space.high)
        motion, z = flat[:self.motion_size], flat[self.motion_size:]
        prediction = self._low + (z + 1.0) * 0.5 * self._span if self.rescale else z
        return {"action": motion.astype(np.float32), "prediction": prediction}

    def flatten(self, motion: np.ndarray, prediction: np.ndarray) -> np.ndarray:
        """The flat action (M + P,) float32 of a motion (M,) and a prediction (P,) in the prediction space's units
        (clipped to its bounds): the inverse of :meth:`action`."""
        p = np.clip(np.asarray(prediction, dtype=np.float64).reshape(self.prediction_size), self._low,
                    self._low + self._span)
        z = 2.0 * (p - self._low) / self._span - 1.0 if self.rescale else p
        return np.concatenate([np.asarray(motion, dtype=np.float64).reshape(self.motion_size), z]).astype(np.float32)


def flat_if_agent(env: gym.Env, **kwargs: Any) -> gym.Env:
    """``env`` in :class:`FlatPrediction` when it runs with ``estimator="agent"``, otherwise ``env`` itself."""
    return FlatPrediction(env, **kwargs) if predicts(env) else env
