"""``active-mpc``: receding-horizon active structure estimation by the cross-entropy method
(docs/maths.md#receding-horizon; docs/baselines.md#active-mpc-measured).

The active-SfM law (``active-sfm``, Spica et al., IEEE T-RO 2014) climbs the *instantaneous* observability
``sigma_min(Omega Omega^T)`` along its gradient, which may stop in local optima of that figure. This planner
optimises the information accumulated over a horizon of H control periods instead, by sampling
sequences of velocity directions and predicting, with compiled models (:mod:`baselines.mpc_kernels`), how the
measured features and the estimated structure move under them. It re-plans at every step (receding horizon) and
applies the first velocity of the best sequence found.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from baselines.active import _centring, _SpeedPolicy
from baselines.mpc_kernels import (
    KIND_CYLINDER,
    KIND_POINTS,
    KIND_SPHERE,
    OBJECTIVE_LOG_DET,
    OBJECTIVE_MIN_EIG,
    cem_search,
)
from vsenvs._checks import check_choice, check_int, check_nonnegative, check_positive
from vsenvs.estimators.sfm_models import CylinderModel, PerspectivePointsModel, PlaneMomentsModel, SphereModel

__all__ = ["ActiveMPCPolicy", "MPC_OBJECTIVES"]

#: the objectives on the information G accumulated over the horizon: its smallest eigenvalue (E-optimal design,
#: the default) or its log-determinant (D-optimal design).
MPC_OBJECTIVES: tuple[str, ...] = ("min-eig", "log-det")
_OBJECTIVE_CODES = {"min-eig": OBJECTIVE_MIN_EIG, "log-det": OBJECTIVE_LOG_DET}
#: the predicted target must stay this many pixels inside the image (the drawn starts keep 20 px).
VIEW_MARGIN_PX = 20.0
#: weight of a predicted step out of view against the normalised objective (which is at most about 1).
VIEW_WEIGHT = 10.0
#: a sphere / cylinder must keep its apparent half-angle below this fraction of the smallest half field of view.
_MAX_ANGLE_FRACTION = 0.8
#: floor on the standard deviation of the sampling distribution (directions are unit vectors).
_MIN_STD = 0.05
#: the inverse depths the prediction uses are clipped into this range (1/m): a diverged estimate must not stop it.
_CHI_RANGE = (1e-3, 1e3)


class ActiveMPCPolicy(_SpeedPolicy):
    """``active-mpc``: receding-horizon maximisation of the information accumulated over H steps, by the
    cross-entropy method over compiled predicted dynamics (docs/maths.md#receding-horizon). Reads no ground truth.

    At every step the planner searches sequences of H unit directions ``d_t`` (``v_t = speed d_t``, the speed
    budget of ``active-sfm``) maximising ``J = lambda_min(G) / (speed^2 H dt)`` (``objective="min-eig"``) or
    ``log det(G / (speed^2 H dt)) / p`` (``"log-det"``), ``G = sum_t Omega(s_t, v_t) Omega(s_t, v_t)^T dt`` the
    observer's information over the horizon at the predicted features ``s_t`` (RK4 of the feature and structure
    dynamics of :mod:`vsenvs.estimators.sfm_models` with the current estimate, and the centring rotation the policy
    applies). Predicted steps that lose the target cost ``10 / H`` each; ``smoothness * sum_t |d_t - d_{t-1}|^2 / H``
    breaks the ties of a flat objective (the sphere's ``|v|^2``) in favour of the current direction. Cross-entropy
    method (Rubinstein 1999): ``iterations`` rounds of ``samples`` Gaussian sequences around the mean (the mean
    itself among them), refitted to the ``elites`` best; the mean is warm-started with the last plan shifted by one
    step. Rotation: the centring law of ``active-sfm``.

    Cost per step: ``samples * iterations`` predicted rollouts of ``horizon`` RK4 steps (64 x 3 x 10 = 1,920 steps
    by default); measured against ``active-sfm`` in docs/baselines.md#active-mpc-measured.

    Environments: PointDepth (any number of points), SphereRadius, CylinderRadius and PlaneStructure with
    ``features="points"`` (v0 and v1 ids); the moment features of PlaneStructure are not planned (ValueError).

    Args:
        horizon: H, control periods planned ahead (integer >= 1; 10 = 0.4 s at dt = 0.04 s).
        samples: sequences drawn per iteration (integer >= 1; the first is the current mean).
        iterations: cross-entropy rounds per step (integer >= 1).
        elites: best sequences the distribution is refitted to (integer in [1, samples]; default samples // 8, at
            least 1: 8 of 64).
        blocks: the horizon is cut into this many segments of (nearly) equal length, each with one direction (move
            blocking: 3 x blocks parameters instead of 3 x H; integer in [1, horizon]).
        objective: ``"min-eig"`` (default) or ``"log-det"``.
        speed: |v| in m/s (default the env's ``max_linear_velocity``).
        direction: the initial mean direction (default that of ``active-sfm``).
        centring_gain: 1/s, the rotation's gain (0 disables it).
        smoothness: weight of the direction changes (>= 0).
        sample_std: initial standard deviation of the sampled directions (> 0; they are unit vectors).
        seed: seed of the sampler (integer >= 0); episode ``reset(seed=e)`` draws from ``(seed, e)``, so equal seeds
            give identical trajectories.
    """

    name = "active-mpc"

    def __init__(self, env: Any, horizon: int = 10, samples: int = 64, iterations: int = 3, elites: int | None = None,
                 blocks: int = 2, objective: str = "min-eig", speed: float | None = None,
                 direction: Sequence[float] | None = None, centring_gain: float = 1.0, smoothness: float = 0.01,
                 sample_std: float = 0.5, seed: int = 0) -> None:
        super().__init__(env, **self.non_default(locals()))
        self.horizon = check_int("horizon", horizon, minimum=1)
        self.samples = check_int("samples", samples, minimum=1)
        self.iterations = check_int("iterations", iterations, minimum=1)
        self.elites = check_int("elites", max(1, self.samples // 8) if elites is None else elites, minimum=1,
                                maximum=self.samples)
        self.blocks = check_int("blocks", blocks, minimum=1, maximum=self.horizon)
        # block b holds the direction over steps [starts[b], starts[b + 1]) (move blocking)
        self._block_of_step = (np.arange(self.horizon) * self.blocks) // self.horizon
        self._block_starts = np.searchsorted(self._block_of_step, np.arange(self.blocks))
        self.objective = str(check_choice("objective", objective, MPC_OBJECTIVES))
        self._setup(speed, direction, centring_gain)
        self.smoothness = check_nonnegative("smoothness", smoothness)
        self.sample_std = check_positive("sample_std", sample_std)
        self.seed = check_int("seed", seed, minimum=0)
        self._kind, self._n = _model_kind(self.base)
        self._bounds, self._min_distance = _view_limits(self.base)
        self._episode_seed: int | None = None
        self.last_plan = np.zeros((self.horizon, 3))
        self.last_objective = float("nan")
        self._reset_state()

    def reset(self, seed: int | None = None) -> None:
        self._episode_seed = None if seed is None else check_int("seed", seed, minimum=0)
        super().reset(seed)

    def _reset_state(self) -> None:
        entropy = [self.seed] if self._episode_seed is None else [self.seed, self._episode_seed]
        self.rng = np.random.default_rng(entropy)
        self._previous = self.direction.copy()
        self._mean = np.tile(self.direction, (self.blocks, 1))

    # ------------------------------------------------------------------ prediction state
    def state(self, info: Mapping[str, Any]) -> np.ndarray | None:
        """The packed state the planner predicts from (:mod:`baselines.mpc_kernels`), from the step's measured
        features, the observer's estimate and the target's centroid with its estimated depth; None when one of
        them is not finite (the target lost)."""
        try:
            s = np.asarray(info["features"], dtype=np.float64).reshape(-1)
            key = "point_estimates" if "point_estimates" in info else "estimate"
            chi = np.asarray(info[key], dtype=np.float64).reshape(-1)
            c = np.asarray(info["centroid"], dtype=np.float64).reshape(-1)
            Z = float(info["centroid_depth"])
        except (KeyError, TypeError, ValueError):
            return None
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(chi)) and np.all(np.isfinite(c)) and np.isfinite(Z)
                and Z > 0.0 and c.shape == (2,)):
            return None
        chi = np.clip(chi, *_CHI_RANGE)
        C = Z * np.array([c[0], c[1], 1.0])
        if self._kind == KIND_POINTS:
            if s.shape != (2 * self._n,) or chi.shape != (self._n,):
                return None
            return np.concatenate([np.column_stack([s.reshape(self._n, 2), chi]).reshape(-1), C])
        if chi.shape != (1,) or s.shape[0] < 3:
            return None
        a = s[3:6] / np.linalg.norm(s[3:6]) if self._kind == KIND_CYLINDER else np.zeros(3)
        return np.concatenate([s[:3], chi, a, C])

    # ------------------------------------------------------------------ planning
    def plan(self, y0: np.ndarray) -> tuple[np.ndarray, float]:
        """Cross-entropy search from the packed state y0 (:func:`baselines.mpc_kernels.cem_search`, one compiled call
        on normal draws of this policy's generator): the best sequence of unit directions (H, 3) found and its
        objective J. Updates the warm start of the next step (the best plan shifted by one step)."""
        noise = self.rng.standard_normal((self.iterations, self.samples, self.blocks, 3))
        blocks, value, _ = cem_search(self._kind, y0, self._n, self._mean, noise, self._block_of_step,
                                      self.sample_std, _MIN_STD, self.elites, self._previous, self.speed, self.dt,
                                      self.centring_gain, self._bounds, self._min_distance,
                                      _OBJECTIVE_CODES[self.objective], VIEW_WEIGHT, self.smoothness)
        best = blocks[self._block_of_step]
        shifted = np.concatenate([best[1:], best[-1:]])
        self._mean = shifted[self._block_starts]
        return best, float(value)

    def twist(self, info: Mapping[str, Any]) -> np.ndarray:
        y0 = self.state(info)
        if y0 is None:
            d = self._previous  # nothing to predict from: hold the direction
        else:
            self.last_plan, self.last_objective = self.plan(y0)
            d = self.last_plan[0]
        self._previous = d.copy()
        v = self.speed * d
        return np.concatenate([v, _centring(info, v, self.centring_gain)])


def _model_kind(base: Any) -> tuple[int, int]:
    """(kind, number of points) of the environment's structure model; ValueError for a model not planned here."""
    model = getattr(base, "structure_model", None)
    if isinstance(model, PlaneMomentsModel):
        raise ValueError("active-mpc plans PlaneStructure with features='points' only; the image-moment features "
                         "(features='moments') have a full 3 x 3 information the planner does not predict")
    if isinstance(model, PerspectivePointsModel):
        return KIND_POINTS, int(model.n_points)
    if isinstance(model, SphereModel):
        return KIND_SPHERE, 1
    if isinstance(model, CylinderModel):
        return KIND_CYLINDER, 1
    raise ValueError(f"active-mpc needs an environment whose structure model is points, a sphere or a cylinder, "
                     f"got {type(model).__name__}")


def _view_limits(base: Any) -> tuple[np.ndarray, float]:
    """Normalized bounds (xmin, xmax, ymin, ymax) shrunk by :data:`VIEW_MARGIN_PX`, and the smallest distance in
    radii ``1 / sin(beta_max)`` of a sphere / cylinder (apparent half-angle at most beta_max)."""
    cam = base.camera
    xmin, xmax, ymin, ymax = cam.normalized_bounds()
    mx, my = VIEW_MARGIN_PX / cam.fx, VIEW_MARGIN_PX / cam.fy
    bounds = np.array([xmin + mx, xmax - mx, ymin + my, ymax - my])
    half = float(np.arctan(np.min(np.abs(bounds))))
    return bounds, float(1.0 / np.sin(_MAX_ANGLE_FRACTION * half))
