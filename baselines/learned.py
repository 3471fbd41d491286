"""``learned-estimator``: a camera moved by a named analytic law, the estimate made by a recurrent network trained by
``vsenvs fit-estimator`` (:mod:`agents.estimator`) instead of by the analytic observer.

The network reads what the observer reads, the agent mode's observation (``estimator="agent"``: the measured
features and the twist applied during the last step, :mod:`vsenvs.envs.prediction`), one step at a time. Its input
at step k is :func:`step_input`, ``[o_k, o_k - o_{k-1}]`` (``o_{-1} = o_0``), standardised with the training data's
mean and standard deviation; its output, de-standardised and mapped back (:func:`decode_target`), is the prediction
of step k, scored against the true value at the start of step k as every agent-mode prediction is. The motion is
exactly that of the law ``motion`` (the same ``predict`` call, its motion part kept), so that ``vsenvs bench`` puts
the network beside the observer on identical seeds and identical motions.

The run folder (``fit-estimator --out DIR``) holds the files named by :data:`MODEL_FILE`, :data:`DATA_SPEC_FILE`
and :data:`NORMALISATION_FILE`; the network needs torch (``pip install 'vsenvs[train]'``), imported only when a
policy is made.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from baselines._base import BaselinePolicy, env_id_of
from vsenvs.registry import ENVS
from vsenvs.wrappers import predicts

__all__ = ["LearnedEstimatorPolicy", "LearnedEstimator", "load_estimator", "step_input", "encode_target",
           "decode_target", "motion_part", "MODEL_FILE", "DATA_SPEC_FILE", "NORMALISATION_FILE", "TORCH_EXTRA"]

#: the trained network: ``{"state_dict", "architecture": {input_size, output_size, hidden, layers}}`` (torch.save).
MODEL_FILE = "model.pt"
#: what was recorded (env id, env kwargs, motions, seeds, sizes), YAML.
DATA_SPEC_FILE = "data.yml"
#: the input and target standardisation and the target transform, YAML.
NORMALISATION_FILE = "normalisation.yml"
#: the extra that installs torch.
TORCH_EXTRA = "vsenvs[train]"


def require_torch(what: str) -> Any:
    """``import torch``, or ValueError naming the extra that installs it."""
    try:
        import torch
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ValueError(f"{what} needs torch, which the extra {TORCH_EXTRA!r} installs: "
                         f"pip install '{TORCH_EXTRA}'") from exc
    return torch


def step_input(observation: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """The network's raw input of one step (2 D,) float64: the observation (D,) and its change since the previous
    step's (zero at the first step, ``previous`` None). The change makes the small image motion of a step visible
    beside the observation's own range."""
    o = np.asarray(observation, dtype=np.float64).reshape(-1)
    d = np.zeros_like(o) if previous is None else o - np.asarray(previous, dtype=np.float64).reshape(-1)
    return np.concatenate([o, d])


def encode_target(y: np.ndarray, norm: Mapping[str, Any]) -> np.ndarray:
    """A target (..., P) in the network's output space: ``log`` where ``norm["transform"]`` is "log" (a positive
    quantity: 1/Z, 1/R, whose errors are relative), then standardised."""
    y = np.asarray(y, dtype=np.float64)
    if norm["transform"] == "log":
        y = np.log(np.maximum(y, 1e-9))
    return (y - np.asarray(norm["target_mean"])) / np.asarray(norm["target_std"])


def decode_target(z: np.ndarray, norm: Mapping[str, Any]) -> np.ndarray:
    """The inverse of :func:`encode_target`: a network output (..., P) as an estimate in the prediction's units."""
    y = np.asarray(z, dtype=np.float64) * np.asarray(norm["target_std"]) + np.asarray(norm["target_mean"])
    return np.exp(y) if norm["transform"] == "log" else y


def motion_part(action: Any, env: Any) -> np.ndarray:
    """The motion of an action a baseline returned for ``env``: ``action["action"]`` of a Dict action, the first M
    entries of a :class:`vsenvs.wrappers.FlatPrediction` action, the action itself in the observer mode."""
    if isinstance(action, Mapping):
        return np.asarray(action["action"], dtype=np.float32)
    flat = env
    while flat is not None and not hasattr(flat, "motion_size"):
        flat = getattr(flat, "env", None)
    a = np.asarray(action, dtype=np.float32).reshape(-1)
    return a[:flat.motion_size] if flat is not None else a


def _read_yaml(path: Path, what: str) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"model: {what} {str(path)!r} cannot be read ({type(exc).__name__}: {exc})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"model: {what} {str(path)!r} must be a mapping, got {type(data).__name__}")
    return data


class LearnedEstimator:
    """A trained estimator loaded from its run folder, run one step at a time (:meth:`reset`, :meth:`step`).

    Attributes:
        data_spec: the run's ``data.yml`` (env id and kwargs of the training data, motions, sizes).
        norm: the run's ``normalisation.yml``.
        net: the :class:`baselines.estimator_net.EstimatorNet` (eval mode, CPU).
    """

    def __init__(self, run_dir: Path, data_spec: dict[str, Any], norm: dict[str, Any], net: Any) -> None:
        self.run_dir = run_dir
        self.data_spec = data_spec
        self.norm = norm
        self.net = net
        self._mean = np.asarray(norm["input_mean"], dtype=np.float64)
        self._std = np.asarray(norm["input_std"], dtype=np.float64)
        self.reset()

    @property
    def observation_size(self) -> int:
        return int(self.data_spec["observation_size"])

    @property
    def prediction_size(self) -> int:
        return int(self.data_spec["prediction_size"])

    def reset(self) -> None:
        """The start of an episode: no history."""
        self._h = None
        self._previous: np.ndarray | None = None

    def step(self, observation: np.ndarray) -> np.ndarray:
        """The estimate (P,) float64 after reading the next observation (D,) of the episode."""
        import torch

        o = np.asarray(observation, dtype=np.float64).reshape(-1)
        if o.shape != (self.observation_size,):
            raise ValueError(f"learned-estimator: the observation has shape {o.shape}, the model "
                             f"{str(self.run_dir)!r} reads ({self.observation_size},)")
        x = (step_input(o, self._previous) - self._mean) / self._std
        self._previous = o
        with torch.no_grad():
            y, self._h = self.net(torch.as_tensor(x, dtype=torch.float32).view(1, 1, -1), self._h)
        return decode_target(y.view(-1).numpy().astype(np.float64), self.norm)

    def sequence(self, observations: np.ndarray) -> np.ndarray:
        """The estimates (T, P) of a whole episode's observations (T, D), from the start of the episode (the same
        numbers as :meth:`step` over them, up to float32 rounding)."""
        import torch

        obs = np.asarray(observations, dtype=np.float64)
        prev = np.concatenate([obs[:1], obs[:-1]])
        x = (np.concatenate([obs, obs - prev], axis=1) - self._mean) / self._std
        with torch.no_grad():
            y, _ = self.net(torch.as_tensor(x, dtype=torch.float32)[None])
        return decode_target(y[0].numpy().astype(np.float64), self.norm)


def load_estimator(run_dir: str | Path) -> LearnedEstimator:
    """The estimator of a ``vsenvs fit-estimator`` run folder.

    Raises:
        ValueError: ``run_dir`` is not a finished run folder (no model, data spec or normalisation), a file cannot
            be read, or torch is missing (naming the extra that installs it).
    """
    if not isinstance(run_dir, (str, Path)) or isinstance(run_dir, bool):
        raise ValueError(f"model must be the path of a vsenvs fit-estimator run folder, got {run_dir!r}")
    folder = Path(run_dir)
    missing = [name for name in (MODEL_FILE, DATA_SPEC_FILE, NORMALISATION_FILE) if not (folder / name).is_file()]
    if missing:
        raise ValueError(f"model must be a finished vsenvs fit-estimator run folder; {str(folder)!r} has no "
                         f"{', '.join(missing)}")
    torch = require_torch("learned-estimator")
    from baselines.estimator_net import EstimatorNet

    data_spec = _read_yaml(folder / DATA_SPEC_FILE, "data spec")
    norm = _read_yaml(folder / NORMALISATION_FILE, "normalisation")
    try:
        saved = torch.load(folder / MODEL_FILE, map_location="cpu", weights_only=True)
        net = EstimatorNet(**saved["architecture"])
        net.load_state_dict(saved["state_dict"])
    except Exception as exc:  # noqa: BLE001 - any failure to read it is a corrupted or foreign file
        raise ValueError(f"model: {str(folder / MODEL_FILE)!r} cannot be read ({type(exc).__name__}: {exc}); the "
                         "file is truncated, corrupted or not written by vsenvs fit-estimator") from exc
    net.eval()
    return LearnedEstimator(folder, data_spec, norm, net)


#: the kinds of the environments with an estimated quantity (``EnvSpec.predicts``), in registry order.
_PREDICTING_KINDS: tuple[str, ...] = tuple(dict.fromkeys(s.kind for s in ENVS if s.predicts))


class LearnedEstimatorPolicy(BaselinePolicy):
    """``learned-estimator``: the motion of the analytic law ``motion`` and the prediction of a recurrent network
    fitted by ``vsenvs fit-estimator``, in the agent-estimation mode (``estimator="agent"``). The module docstring
    says what the network reads and when its prediction is scored (docs/learned-perception.md#learned-estimator).

    Args:
        model: the run folder of ``vsenvs fit-estimator`` (its ``model.pt``, ``data.yml``, ``normalisation.yml``).
        motion: the baseline spec whose motion the camera follows, step for step (``active-sfm``,
            ``constant-velocity``, ``random``, ... as ``vsenvs bench`` spells it); it must support the environment.
    """

    name = "learned-estimator"
    kinds = _PREDICTING_KINDS

    def __init__(self, env: Any, model: str | None = None, motion: str = "active-sfm") -> None:
        super().__init__(env, **self.non_default(locals()))
        if model is None:
            raise ValueError("model must be the run folder of vsenvs fit-estimator "
                             "(learned-estimator:model=DIR,motion=active-sfm), got none")
        self.estimator = load_estimator(model)
        if not isinstance(motion, str) or motion.split(":")[0] == self.name:
            raise ValueError(f"motion must be the spec of an analytic baseline, got {motion!r}")
        if not predicts(env):
            raise ValueError("learned-estimator needs an environment made with estimator='agent' (vsenvs bench "
                             "--env-kwargs estimator=agent ...): it predicts the estimated quantity")
        trained_on = str(self.estimator.data_spec["env"])
        mine = env_id_of(env)
        if mine is not None and mine != trained_on:
            raise ValueError(f"model {str(model)!r} was fitted on {trained_on}, not on {mine}")
        space = self.base.observation_space
        shape = getattr(space, "shape", None)
        if shape is None or shape != (self.estimator.observation_size,):
            raise ValueError(f"model {str(model)!r} reads observations of shape ({self.estimator.observation_size},) "
                             f"(obs_mode='features' of {trained_on}), the environment's are {space}")
        if self.base.prediction_space.shape != (self.estimator.prediction_size,):
            raise ValueError(f"model {str(model)!r} predicts ({self.estimator.prediction_size},), the environment's "
                             f"prediction space is {self.base.prediction_space}")
        from baselines import make_baseline

        #: the law whose motion the camera follows.
        self.law = make_baseline(motion, env)
        self._observation: np.ndarray | None = None

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.law.reset(seed=seed)

    def _reset_state(self) -> None:
        self.estimator.reset()

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True,
                info: Any = None) -> tuple[Any, Any]:
        """The law's motion and the network's prediction, as :meth:`BaselinePolicy.predict` returns them (a flat
        action through :class:`vsenvs.wrappers.FlatPrediction`, or the Dict action)."""
        obs = np.asarray(observation, dtype=np.float64)
        self._observation = obs[0] if obs.ndim == 2 and obs.shape[0] == 1 else obs
        self._law_observation = observation
        return super().predict(observation, state=state, episode_start=episode_start, deterministic=deterministic,
                               info=info)

    def action(self, info: Mapping[str, Any]) -> np.ndarray:
        """The motion the law ``motion`` gives for this step (its own ``predict``)."""
        return motion_part(self.law.predict(self._law_observation, info=info)[0], self.env)

    def prediction(self, info: Mapping[str, Any]) -> np.ndarray:
        """The network's estimate after the observation of this step."""
        return self.estimator.step(self._observation)
