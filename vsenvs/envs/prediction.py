"""The agent-estimation mode of the environments (``estimator="agent"``): the agent predicts the estimated quantity
itself, and is scored by the error measure the analytic observer is scored by.

With ``estimator="agent"`` an environment that estimates something (``EnvSpec.predicts``) takes a
``gymnasium.spaces.Dict`` action ``{"action": <the usual Box>, "prediction": Box(P)}``, the layout of ap_gym's
``ActivePerceptionActionSpace`` (the ``ap-gym`` package; :mod:`vsenvs.ap` adapts the environments to it), and
its observation holds the measurements only (the columns of the observer's estimate are removed).
The prediction of step k is scored against the true value at the start of that step, the instant of the last
observation the agent saw: the prediction is made from the measurements up to that instant, as the observer's
estimate of that instant is (``info["prediction"]["target"]``, ap_gym's convention). The analytic observer still
runs on the same measurements; its estimate and error at the end of the step are ``info["observer_estimate"]`` and
``info["observer_error"]``, so a policy that predicts the observer's estimate of the previous step earns the
estimation term the observer mode earned one step earlier (tests/envs/test_agent_estimator.py).

:class:`PredictionLoss` is the environment's ``loss_fn``: the estimation cost of a prediction, the negated estimation
reward terms (``w_e min(e, 2)`` with the environment's own error measure e). :func:`vsenvs.wrappers.FlatPrediction`
turns the Dict action into one Box for learners that take a Box.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from vsenvs._checks import check_choice

__all__ = ["ESTIMATORS", "AgentEstimation", "PredictionLoss", "split_action", "prediction_info"]

#: The values of the environments' ``estimator`` argument: the analytic observer estimates (the default, every
#: published result), or the agent predicts (module docstring).
ESTIMATORS: tuple[str, ...] = ("observer", "agent")


class PredictionLoss:
    """The loss of a prediction against its target: the environment's estimation cost (the negated estimation terms
    of its reward, >= 0), over one prediction (P,) or a batch (..., P).

    Args:
        cost: the environment's cost of one prediction (P,) against one target (P,), float64 arrays.
        error: the environment's error measure of one prediction against one target (what the cost is made of).
        size: P.
    """

    def __init__(self, cost: Callable[[np.ndarray, np.ndarray], float],
                 error: Callable[[np.ndarray, np.ndarray], float], size: int) -> None:
        self._cost = cost
        self._error = error
        self.size = int(size)

    def __call__(self, prediction: np.ndarray, target: np.ndarray, batch_shape: tuple[int, ...] = ()) -> np.ndarray:
        """The cost of each prediction (``batch_shape``), float32 as ap_gym's losses: predictions and targets of
        shape ``(*batch_shape, P)``."""
        return self._each(self._cost, prediction, target, batch_shape)

    def errors(self, prediction: np.ndarray, target: np.ndarray, batch_shape: tuple[int, ...] = ()) -> np.ndarray:
        """The estimation error of each prediction (``batch_shape``), float32 (``info["estimation_error"]``)."""
        return self._each(self._error, prediction, target, batch_shape)

    def _each(self, f: Callable[[np.ndarray, np.ndarray], float], prediction: np.ndarray, target: np.ndarray,
              batch_shape: tuple[int, ...]) -> np.ndarray:
        p = np.asarray(prediction, dtype=np.float64).reshape(-1, self.size)
        t = np.asarray(target, dtype=np.float64).reshape(-1, self.size)
        if p.shape != t.shape:
            raise ValueError(f"prediction and target must have the same shape (..., {self.size}), got "
                             f"{np.shape(prediction)} and {np.shape(target)}")
        out = np.array([f(pi, ti) for pi, ti in zip(p, t)], dtype=np.float32)
        return out.reshape(tuple(batch_shape))


def split_action(action: object, space: spaces.Dict) -> tuple[object, np.ndarray]:
    """The motion and the prediction (float64, checked) of an agent-mode action.

    Args:
        action: a mapping with exactly the keys ``"action"`` and ``"prediction"``.
        space: the environment's Dict action space.

    Raises:
        ValueError: not a mapping of those keys, or a prediction of the wrong shape, not numeric, NaN or infinite
            (naming the prediction space).
    """
    if not isinstance(action, Mapping) or set(action) != {"action", "prediction"}:
        got = sorted(action) if isinstance(action, Mapping) else type(action).__name__
        raise ValueError("with estimator='agent' the action must be a dict with keys 'action' (the motion) and "
                         f"'prediction' (a point of the prediction space {space['prediction']}), got {got}")
    pred_space = space["prediction"]
    try:
        prediction = np.asarray(action["prediction"], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"action['prediction'] must be a numeric array of the prediction space {pred_space}, "
                         f"got {type(action['prediction']).__name__}") from exc
    if prediction.shape != pred_space.shape:
        raise ValueError(f"action['prediction'] must have shape {pred_space.shape} (the prediction space "
                         f"{pred_space}), got shape {prediction.shape}")
    if not np.all(np.isfinite(prediction)):
        raise ValueError(f"action['prediction'] must be finite (the prediction space {pred_space}), got "
                         f"{prediction.tolist() if prediction.size <= 16 else 'an array with NaN/inf'}")
    return action["action"], prediction


def prediction_info(target: np.ndarray, cost: float | None, error: float | None) -> dict[str, Any]:
    """``info["prediction"]`` in ap_gym's layout: the target the step's prediction is scored against and, after a
    step (``cost`` not None), its loss and metrics (the estimation error)."""
    out: dict[str, Any] = {"target": np.asarray(target, dtype=np.float32).copy()}
    if cost is not None:
        out["loss"] = np.float32(cost)
        out["metrics"] = {"estimation_error": np.float32(error)}
    return out


class AgentEstimation:
    """The agent-estimation mode of an environment (module docstring), shared by every environment class.

    The class sets ``self.estimator`` through :meth:`_check_estimator` early in its constructor, calls
    :meth:`_make_prediction_spaces` once its motion ``action_space``, its ``_feature_space`` and its
    ``observation_space`` exist, keeps the truth of the reset with :meth:`_reset_prediction`, scores each step's
    prediction with :meth:`_score_prediction` and adds :meth:`_prediction_info` to its info. It implements the hooks
    :meth:`_prediction_bounds`, :meth:`_estimate_columns`, :meth:`_estimate_error` and, where it observes more than
    its feature vector's measured columns, :meth:`_agent_feature_bounds` and :meth:`_agent_features`.
    """

    estimator: str = "observer"
    #: the reward terms that score the estimate (their negated sum is the step's loss; the others make the base
    #: reward): a class whose estimation cost has other terms names them.
    estimation_term_names: ClassVar[tuple[str, ...]] = ("estimation",)
    version: int
    obs_mode: str
    reward_weights: dict[str, float]
    action_space: spaces.Space
    observation_space: spaces.Space
    _feature_space: spaces.Box

    def _check_estimator(self, estimator: str) -> str:
        """``estimator``, one of :data:`ESTIMATORS`; "agent" only for an environment with an estimated quantity
        (``EnvSpec.predicts`` of :mod:`vsenvs.registry`; a class outside the registry when it defines the hooks)."""
        from vsenvs.registry import ENVS, spec_of_class

        check_choice("estimator", estimator, ESTIMATORS)
        if estimator == "agent":
            try:
                can = spec_of_class(type(self), self.version).predicts
            except ValueError:
                can = type(self)._prediction_bounds is not AgentEstimation._prediction_bounds
            if not can:
                names = ", ".join(spec.id for spec in ENVS if spec.predicts and spec.version == self.version)
                raise ValueError(f"estimator='agent' needs an environment with an estimated quantity ({names}); "
                                 f"{type(self).__name__} estimates none: estimator must be 'observer'")
        return estimator

    def _make_prediction_spaces(self) -> None:
        """The agent mode's spaces (ap_gym's layout): the Dict action of the motion and the prediction, the
        prediction-target space, the loss, and the observation of the measurements (the feature vector without
        the columns of :meth:`_estimate_columns`, then :meth:`_agent_features`)."""
        low, high = (np.asarray(b, dtype=np.float32) for b in self._prediction_bounds())
        motion = self.action_space
        self.action_space = spaces.Dict({"action": motion, "prediction": spaces.Box(low, high, dtype=np.float32)})
        #: the space of the true values a prediction is scored against (ap_gym's ``prediction_target_space``).
        self.prediction_target_space = spaces.Box(low.copy(), high.copy(), dtype=np.float32)
        #: the estimation cost of a prediction against its target (ap_gym's ``loss_fn``; :class:`PredictionLoss`).
        self.loss_fn = PredictionLoss(self._estimation_cost, self._estimate_error, low.shape[0])
        features = self._feature_space
        keep = np.setdiff1d(np.arange(features.shape[0]), np.asarray(self._estimate_columns(), dtype=int))
        #: the columns of the feature vector the agent mode observes (the measurements; the estimate's removed).
        self._measured_columns = keep
        extra_low, extra_high = (np.asarray(b, dtype=np.float32) for b in self._agent_feature_bounds())
        #: the bounds of the entries the agent mode observes beyond the feature vector's (:meth:`_agent_features`)
        self._agent_extra_space = spaces.Box(extra_low, extra_high, dtype=np.float32)
        measured = spaces.Box(np.concatenate([features.low[keep], extra_low]),
                              np.concatenate([features.high[keep], extra_high]), dtype=np.float32)
        if self.obs_mode == "features":
            self.observation_space = measured
        elif self.obs_mode == "rgb+features":
            self.observation_space = spaces.Dict({"features": measured, "rgb": self.observation_space["rgb"]})

    def _measured_features(self, features: np.ndarray, meas: Any) -> np.ndarray:
        """The agent mode's feature observation from the clipped float32 feature vector: its measured columns, then
        :meth:`_agent_features` clipped to their bounds."""
        space = self._agent_extra_space
        extra = np.clip(self._agent_features(meas), space.low, space.high).astype(np.float32)
        return np.concatenate([features[self._measured_columns], extra])

    @property
    def prediction_space(self) -> spaces.Box:
        """The Box of the agent's prediction (``estimator="agent"`` only), in the parametrisation of
        ``info["estimate"]``."""
        if self.estimator != "agent":
            raise AttributeError("prediction_space exists with estimator='agent' only")
        return self.action_space["prediction"]

    # ------------------------------------------------------------------ hooks
    def _prediction_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Low/high bounds (P,) of the prediction, in the parametrisation of ``info["estimate"]``."""
        raise NotImplementedError

    def _estimate_columns(self) -> np.ndarray:
        """The indices of the feature vector that hold the observer's estimate (or quantities made from it): the
        agent mode observes the others."""
        raise NotImplementedError

    def _agent_feature_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Low/high bounds of the measurements the agent mode observes beyond the feature vector's own (the
        observer reads them, the observer mode's observation states its estimate instead); none by default."""
        return np.zeros(0), np.zeros(0)

    def _agent_features(self, meas: Any) -> np.ndarray:
        """The entries of :meth:`_agent_feature_bounds` at this step (appended to the measured columns)."""
        return np.zeros(0)

    def _estimate_error(self, estimate: np.ndarray, truth: np.ndarray) -> float:
        """The error measure of an estimate (P,) against the true value (P,), float64: the one the observer is
        scored by (``info["estimation_error"]``)."""
        raise NotImplementedError

    def _estimation_cost(self, estimate: np.ndarray, truth: np.ndarray) -> float:
        """The estimation cost of an estimate (>= 0): the negated estimation term ``w_e min(e, 2)`` with e =
        :meth:`_estimate_error`."""
        return float(self.reward_weights.get("estimation", 0.0) * min(self._estimate_error(estimate, truth), 2.0))

    # ------------------------------------------------------------------ scoring
    def _reset_prediction(self, observer: tuple) -> tuple:
        """At the reset: keep the observer's estimation ``(error, estimate, truth, sigma_min)`` and its truth, the
        target of the first prediction; returns the reset's estimation tuple (no prediction yet: NaN)."""
        self._observer_estimation = observer
        target = self._prediction_target = np.array(observer[2], dtype=np.float64)
        return math.nan, np.full(target.shape, np.nan), target, observer[3]

    def _score_prediction(self, prediction: np.ndarray, observer: tuple) -> tuple:
        """The step's estimation tuple of the agent mode, ``(error, prediction, target, sigma_min)``, scoring the
        prediction against the target of the step (the true value at its start); keeps the observer's estimation
        for the info and its truth as the next step's target."""
        target = self._prediction_target
        self._scored_prediction, self._scored_target = prediction, target
        self._observer_estimation = observer
        self._prediction_target = np.array(observer[2], dtype=np.float64)
        return self._estimate_error(prediction, target), prediction, target, observer[3]

    def _prediction_info(self, terms: dict[str, float] | None, error: float, target: np.ndarray) -> dict[str, Any]:
        """The agent mode's info entries: the observer's estimate and error at the end of the step
        (``observer_estimate``, ``observer_error``), ``prediction`` in ap_gym's layout (the target and, after a
        step (``terms`` not None), the loss and the estimation error) and, after a step, ``base_reward``: the
        reward without the estimation cost (ap_gym's ``reward = base_reward - loss``)."""
        observer = self._observer_estimation
        out: dict[str, Any] = {"observer_estimate": np.array(observer[1], dtype=np.float64),
                               "observer_error": float(observer[0])}
        if terms is None:
            out["prediction"] = prediction_info(target, None, None)
            return out
        # the step's estimation terms are its estimation cost (:meth:`_estimation_cost`) of the scored prediction
        cost = -sum(terms[name] for name in self.estimation_term_names)
        out["prediction"] = prediction_info(target, cost, error)
        out["base_reward"] = float(sum(terms.values())) + cost
        return out
