"""DenseDepth-v0: move the camera so that the dense inverse-depth map of a textured scene converges fast."""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, ClassVar

import cv2
import numpy as np
from numba import njit

from vsenvs._checks import as_array, check_nonnegative, check_positive
from vsenvs.envs.base import Measurement, VisualServoEnv
from vsenvs.envs.observers import draw_initial_factor, relative_error
from vsenvs.estimators.dense import DenseDepthObserver, observability_matrix
from vsenvs.geometry import exp_so3, homogeneous
from vsenvs.sim import procedural_texture

__all__ = ["DenseDepthEnv", "SCENE_TEXTURE_SCALES", "scene_texture"]

SCENE_TEXTURE_SCALES = (0.03, 0.06, 0.12, 0.24)
"""Standard deviations (m) of the octaves of the scene's procedural textures: the finest, 3 cm, spans about 1.6
pixels of the default 84 x 84 working image at 1 m, so that the image is band-limited at the working resolution
(the observer's brightness prediction needs gradients that a few pixels resolve)."""
SCENE_TEXEL = 0.005  # m
N_TEXTURES = 8  # textures drawn per episode from a fixed pool (each is made once per process)
PLANE_SIZE = 3.0  # m, the background plane's side
_FAR_FRACTION = 0.5  # below this fraction of the image on the scene, the scene counts as lost
_JUMP = 0.05  # a relative depth jump between neighbours above this is a depth discontinuity


@njit(cache=True)
def _away_from_jumps(Z: np.ndarray, on: np.ndarray, border: np.ndarray, jump_ratio: float, out: np.ndarray) -> None:
    """``out = border & on & ~near_jump`` (each (H, W) bool), near_jump the pixels within 2 (Chebyshev) of a depth
    jump: a pixel whose depth Z (H, W, m) differs from a 4-neighbour's by more than ``jump_ratio`` of the smaller of
    the two (both pixels of the pair jump). One compiled pass for what the evaluation mask did with whole-image
    differences and a 5 x 5 dilation (the same tests on the same doubles, hence the same mask)."""
    H, W = Z.shape
    jump = np.zeros((H + 4, W + 4), dtype=np.uint8)  # padded by 2: the dilation's loops need no clamped index
    for i in range(H):
        for j in range(W - 1):
            a = np.uint8(abs(Z[i, j + 1] - Z[i, j]) / min(Z[i, j + 1], Z[i, j]) > jump_ratio)
            jump[i + 2, j + 2] |= a
            jump[i + 2, j + 3] |= a
    for i in range(H - 1):
        for j in range(W):
            a = np.uint8(abs(Z[i + 1, j] - Z[i, j]) / min(Z[i + 1, j], Z[i, j]) > jump_ratio)
            jump[i + 2, j + 2] |= a
            jump[i + 3, j + 2] |= a
    rows = np.zeros((H + 4, W), dtype=np.uint8)  # the dilation along each row, then along each column
    for i in range(2, H + 2):
        for j in range(W):
            rows[i, j] = jump[i, j] | jump[i, j + 1] | jump[i, j + 2] | jump[i, j + 3] | jump[i, j + 4]
    for i in range(H):
        for j in range(W):
            near = rows[i, j] | rows[i + 1, j] | rows[i + 2, j] | rows[i + 3, j] | rows[i + 4, j]
            out[i, j] = border[i, j] and on[i, j] and near == 0


@lru_cache(maxsize=4 * N_TEXTURES)
def scene_texture(size: float, seed: int, face: int = 0) -> np.ndarray:
    """The (read-only) procedural texture of a square of side ``size`` (m) of the scene, texture ``seed`` of the
    pool, ``face`` of a box (0 for the plane)."""
    tex = procedural_texture((size, size), seed=(seed, face), texel=SCENE_TEXEL, scales=SCENE_TEXTURE_SCALES)
    tex.setflags(write=False)
    return tex


class DenseDepthEnv(VisualServoEnv):
    """Estimate the dense inverse-depth map of a textured scene as fast as possible at a bounded camera speed.

    ## Description

    The camera (on the Panda's hand, or free-flying) looks at a textured scene: a large textured plane, tilted,
    behind two textured boxes, all drawn per episode. The env's observer (dense photometric structure from motion,
    :class:`vsenvs.estimators.dense.DenseDepthObserver`; Zarrouati, Aldea and Rouchon, ACC 2012; see
    docs/maths.md#dense-photometric-sfm) estimates the inverse depth zeta = 1/Z at every pixel of the luminance
    image (rendered under flat lighting: brightness constancy holds) from the image sequence and the known camera
    twist. The depth is observable where ``sigma = |grad Y . psi(v)| > 0``: under translation, at textured pixels,
    for motions across the image contours. The camera's motion decides where and how fast the map converges.

    The observer runs on the observation image (``image_size``, default 84 x 84, the camera's intrinsics scaled).

    ## Action space

    ``Box(-1, 1, (6,), float32)``: camera twist (v, w) in the camera frame, linear first; v is scaled by
    ``max_linear_velocity`` (m/s) and limited in norm to it, w by ``max_angular_velocity`` (rad/s) per component.

    ## Observation space (``obs_mode="features"``)

    Coarse grids of G = 12 x 16 = 192 cells (area averages of the working image, row-major, top row first):

    | index | meaning | unit | range |
    |---|---|---|---|
    | 0 .. G-1 | estimated depth 1/mean(zeta-hat) per cell | m | [0, 5] |
    | G .. 2G-1 | observability mean(sigma) per cell, divided by max_linear_velocity | grey s/m | [0, 20] |
    | 2G .. 3G-1 | error proxy ``h mean|Y-hat - Y| / mean(sigma zeta-hat)`` per cell | - | [0, 2] |
    | 3G .. 3G+5 | the twist applied during the last step, divided by the action scale | - | [-1, 1] |

    The error proxy is the relative inverse-depth error that the photometric innovation implies once Y-hat has
    settled (``e_Y ~ -(grad Y . psi) e_zeta / h``); it is known to the agent (no ground truth).
    ``obs_mode="rgb"``: the eye-in-hand image (84 x 84 x 3 uint8 by default); ``"rgb+features"``: a Dict of both.

    ## Rewards

    ``reward = sum(info["reward_terms"].values())`` with ``estimation = -w_e min(e, 2)``, e the mean relative
    inverse-depth error ``|zeta-hat - zeta| / zeta`` over the evaluation mask: the pixels of the working image at
    least 3 pixels from its border, on the scene, at least 2 pixels from a depth discontinuity (a relative depth
    jump above 5 % between neighbours: occlusion edges, where brightness constancy fails) and textured (the local
    mean of ``|grad Y|^2`` over 5 x 5 pixels at least 10 % of its median over the scene);
    ``effort = -w_u |a|^2 / 6``; ``visibility = -w_v`` when the scene is lost. Defaults w_e = 1, w_u = 0.01,
    w_v = 50.

    ## Starting state

    From the camera's starting pose (the Panda's home pose, or the free camera's default pose): the plane (3 x 3 m)
    centred on the optical axis at a depth uniform in [1.0, 1.3] m, tilted about its x and y axes by angles
    uniform in [-20, 20] degrees; two cubes of edge uniform in [0.15, 0.25] m (rounded to 1 cm) at depths uniform
    in [0.6, 0.8] m and normalized image positions uniform in [-0.3, 0.3]^2, turned about the optical axis by up
    to 30 degrees; textures drawn from a pool of 8. The initial estimate is uniform: zeta-hat(0) = (1 / median
    true depth) times a factor log-uniform in [1/2, 1/1.25] U [1.25, 2]. ``reset(options=...)`` accepts
    ``"initial_depth"`` (a uniform Z-hat(0), m).

    ## Episode end

    Success (terminated, ``info["is_success"]``): the error stays below 5 % for 0.2 s. Failure (terminated): the
    plane's centre leaves the image (2-pixel margin) or less than half the image sees the scene. Truncation:
    150 steps (6 s).

    ## Arguments

    The common arguments of :class:`vsenvs.envs.base.VisualServoEnv` (``robot``, ``dt`` = 0.04 s, ``obs_mode``,
    ``measurement`` (only ``"projection"``: the luminance is always the rendered image, the plane's centre is
    projected), ``pixel_noise`` (on the plane centre's projection), ``camera``, ``max_linear_velocity`` = 0.1 m/s,
    ``max_angular_velocity`` = 0.5 rad/s, ``reward_weights``, ``render_mode``, ``image_size`` (also the observer's
    working resolution), ``control_mode``), plus ``observer_gain`` (alpha, default 200), ``luminance_gain``
    (h, default 10 /s), ``diffusion`` (k, default 0.02) and ``luminance_noise`` (std of Gaussian noise added to
    the grey levels, in [0, 1] units; default 0).

    ## Version history

    * v1 (``DenseDepth-v1``, ``version=1``): the success-aligned rewards of ``docs/environments.md`` ("v1 rewards"),
      with the dynamics, observations and success rule of v0: c = 2 w_e + w_u (2.01 by default); a ``success`` term
      ``B = c (T + 1)`` on the step that ends in success (T = 150 steps, the registered time limit), and a loss of the
      target charged ``-(w_v + c n)``, n the steps it skips. Every other step returns a reward in ``[-c, 0]``, so a
      success returns at least ``B - c k >= c > 0`` and any other episode at most 0.
    * v0: initial version.
    """

    reset_options: ClassVar[tuple[str, ...]] = ("initial_depth",)
    estimation_tolerance: ClassVar[float] = 0.05
    grid: ClassVar[tuple[int, int]] = (12, 16)

    def __init__(self, observer_gain: float = 200.0, luminance_gain: float = 10.0, diffusion: float = 0.02,
                 luminance_noise: float = 0.0, **kwargs: Any) -> None:
        self.observer_gain = check_positive("observer_gain", observer_gain)
        self.luminance_gain = check_positive("luminance_gain", luminance_gain)
        self.diffusion = check_nonnegative("diffusion", diffusion)
        self.luminance_noise = check_nonnegative("luminance_noise", luminance_noise)
        super().__init__(**kwargs)
        if self.measurement != "projection":
            raise ValueError("measurement must be 'projection' for DenseDepth (the luminance is always the rendered "
                             f"image; only the plane centre is projected); got {self.measurement!r}")
        self.observer = DenseDepthObserver(self.obs_camera, h=self.luminance_gain, alpha=self.observer_gain,
                                           k=self.diffusion)
        cam = self.obs_camera
        self._border = np.zeros((cam.height, cam.width), dtype=bool)
        self._border[3:-3, 3:-3] = True

    # -------------------------------------------------------------- scene
    def _feature_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        g = self.grid[0] * self.grid[1]
        low = np.concatenate([np.zeros(3 * g), -np.ones(6)])
        high = np.concatenate([np.full(g, 5.0), np.full(g, 20.0), np.full(g, 2.0), np.ones(6)])
        return low, high

    def _spawn(self, options: dict[str, Any]) -> None:
        rng = self.np_random
        wMc = self.robot.camera_pose()
        depth = rng.uniform(1.0, 1.3)
        tilt = np.radians(rng.uniform(-20.0, 20.0, size=2))
        cMp = homogeneous(exp_so3(np.array([tilt[0], 0.0, 0.0])) @ exp_so3(np.array([0.0, tilt[1], 0.0])),
                          np.array([0.0, 0.0, depth]))
        seeds = rng.integers(0, N_TEXTURES, size=3)
        self._wMp = wMc @ cMp
        self.sim.add_textured_plane("plane", self._wMp, size=(PLANE_SIZE, PLANE_SIZE),
                                    texture=scene_texture(PLANE_SIZE, int(seeds[0])))
        for k in range(2):
            edge = round(float(rng.uniform(0.15, 0.25)), 2)  # to 1 cm: a few shapes and textures, reused
            Z = rng.uniform(0.6, 0.8)
            xy = rng.uniform(-0.3, 0.3, size=2)
            yaw = np.radians(rng.uniform(-30.0, 30.0))
            cMb = homogeneous(exp_so3(np.array([0.0, 0.0, yaw])), np.array([xy[0] * Z, xy[1] * Z, Z + edge / 2]))
            face = scene_texture(edge, int(seeds[1 + k]), 1 + k)
            self.sim.add_textured_box(f"box{k}", wMc @ cMb, size=(edge, edge, edge), textures=[face] * 6)
        if "initial_depth" in options:
            self._initial_depth = check_positive("options['initial_depth']",
                                                 as_array("options['initial_depth']", options["initial_depth"], ()))
            if not math.isfinite(1.0 / self._initial_depth):  # a subnormal depth: the inverse depth overflows
                raise ValueError(f"options['initial_depth'] must be > 0 with a finite inverse depth 1/Z (m^-1), got "
                                 f"{self._initial_depth!r}")
        else:
            self._initial_depth = None

    def _measure(self) -> Measurement:
        wMc = self.robot.camera_pose()
        cam = self.obs_camera
        I, Z = self.sim.render_luminance(cam, wMc)
        Y = I * (1.0 / 255.0)
        if self.luminance_noise > 0.0:
            Y += self.np_random.normal(0.0, self.luminance_noise, size=Y.shape)
        self._Y, self._Z = Y, Z
        self._on_scene = Z < self.sim.render_far * 0.999
        centre = wMc[:3, :3].T @ (self._wMp[:3, 3] - wMc[:3, 3])
        if centre[2] > 1e-6:
            xy = centre[:2] / centre[2]
            if self.pixel_noise > 0.0:
                xy = xy + self.np_random.normal(0.0, self.pixel_noise, size=2) / cam.focal
            uv = cam.normalized_to_pixel(xy)
            inside = bool(cam.in_image(uv, margin=self.border_margin * cam.width / self.camera.width))
        else:
            xy, uv, inside = np.full(2, np.nan), np.full(2, np.nan), False
        visible = inside and float(self._on_scene.mean()) >= _FAR_FRACTION
        return Measurement(s=np.asarray(xy, dtype=np.float64), visible=visible,
                           centroid=np.asarray(xy, dtype=np.float64) if visible else np.full(2, np.nan),
                           pixels=np.asarray(uv, dtype=np.float64).reshape(1, 2))

    # -------------------------------------------------------------- observer
    def _reset_observer(self) -> None:
        scene = self._Z[self._on_scene]
        Zmed = float(np.median(scene)) if scene.size else 1.0
        if self._initial_depth is not None:
            zeta0 = 1.0 / self._initial_depth
        else:
            zeta0 = float(draw_initial_factor(self.np_random, 1)[0]) / Zmed
        self.observer.reset(self._Y, zeta0)

    def _update_observer(self, meas: Measurement, twist: np.ndarray) -> None:
        self.observer._update(self._Y, twist, self.dt)

    def evaluation_mask(self) -> np.ndarray:
        """(H, W) bool: the pixels the estimation error is averaged over (class docstring, Rewards)."""
        on = self._on_scene
        smooth = np.empty_like(on)  # inside the border, on the scene, at least 2 pixels from a depth jump
        _away_from_jumps(self._Z, on, self._border, _JUMP, smooth)
        gx, gy = self.observer._gx, self.observer._gy
        energy = cv2.blur(gx * gx + gy * gy, (5, 5))
        ref = float(np.median(energy[on])) if on.any() else 0.0
        return smooth & (energy >= 0.1 * ref)

    def _estimation(self) -> tuple[float, np.ndarray, np.ndarray, float]:
        zeta = 1.0 / self._Z
        zhat = self.observer._zeta
        mask = self.evaluation_mask()
        self._mask = mask
        if mask.any():
            err = float(np.mean(np.abs(zhat[mask] - zeta[mask]) / zeta[mask]))
            sigma2 = float(np.mean(self.observer._sigma[mask] ** 2))
        else:
            err, sigma2 = 2.0, 0.0
        # coarse grids (area averages) of the estimate and the truth: the info's estimate / true_value
        size = (self.grid[1], self.grid[0])
        self._grid_zhat = cv2.resize(zhat, size, interpolation=cv2.INTER_AREA)
        self._grid_zeta = cv2.resize(zeta, size, interpolation=cv2.INTER_AREA)
        return err, self._grid_zhat.reshape(-1), self._grid_zeta.reshape(-1), sigma2 if self._meas.visible else 0.0

    def observability_matrix(self) -> np.ndarray:
        """(3, 3) M with ``mean_pi (grad Y . psi(v))^2 = v^T M v`` over the measured image (no ground truth):
        :func:`vsenvs.estimators.dense.observability_matrix` of the last image's gradient."""
        return observability_matrix(self.observer._gx, self.observer._gy, self.obs_camera)

    def bare_render(self) -> np.ndarray:
        """The luminance and depth render of the scene at the current pose and the working resolution alone (what
        a features step renders; for timing the rest of the step against it)."""
        return self.sim.render_luminance(self.obs_camera, self.robot.camera_pose())

    def scene_depth(self) -> float:
        """The estimated depth (m) of the scene: 1 / the median of the coarse grid of zeta-hat (no ground truth)."""
        return float(1.0 / np.median(self._grid_zhat))

    def _feature_vector(self, meas: Measurement) -> np.ndarray:
        obs = self.observer
        size = (self.grid[1], self.grid[0])
        depth = 1.0 / np.maximum(self._grid_zhat, 1e-6)
        sigma = cv2.resize(obs._sigma, size, interpolation=cv2.INTER_AREA) / self.max_linear_velocity
        innov = cv2.resize(np.abs(obs._yhat - obs._Y), size, interpolation=cv2.INTER_AREA)
        scale = cv2.resize(obs._sigma * obs._zeta, size, interpolation=cv2.INTER_AREA)
        proxy = np.minimum(obs.h * innov / np.maximum(scale, 1e-9), 2.0)
        return np.concatenate([np.minimum(depth, 5.0).reshape(-1), sigma.reshape(-1), proxy.reshape(-1),
                               self._scaled_twist()])

    def _extra_info(self, meas: Measurement) -> dict[str, Any]:
        info = {
            "depths": 1.0 / self._grid_zeta.reshape(-1),
            "depth_estimates": 1.0 / np.maximum(self._grid_zhat.reshape(-1), 1e-6),
            "centroid_depth": self.scene_depth(),
            "mask_fraction": float(self._mask.mean()),
            "substeps": int(self.observer.last_substeps),
        }
        if self.estimator == "agent":  # the observer's grid scored as a prediction is
            info["observer_grid_error"] = self._estimate_error(self._grid_zhat.reshape(-1),
                                                               self._grid_zeta.reshape(-1))
        return info

    # -------------------------------------------------------------- agent estimation
    def _prediction_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The prediction: zeta = 1/Z per cell of the coarse grid (G,), the area mean of the true zeta over the
        cell (``info["true_value"]``), 1/m in [0, 10]."""
        g = self.grid[0] * self.grid[1]
        return np.zeros(g), np.full(g, 10.0)

    def _estimate_columns(self) -> np.ndarray:
        g = self.grid[0] * self.grid[1]
        return np.concatenate([np.arange(g), np.arange(2 * g, 3 * g)])  # the depth grid and the error proxy

    def _agent_feature_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The luminance grid (G,) in [0, 1] (the area mean of the measured grey levels per cell)."""
        g = self.grid[0] * self.grid[1]
        return np.zeros(g), np.ones(g)

    def _agent_features(self, meas: Measurement) -> np.ndarray:
        size = (self.grid[1], self.grid[0])
        return cv2.resize(self._Y, size, interpolation=cv2.INTER_AREA).reshape(-1)

    def _estimate_error(self, estimate: np.ndarray, truth: np.ndarray) -> float:
        """With ``estimator="agent"``: the mean relative error over the G cells of the coarse grid
        (:func:`vsenvs.envs.observers.relative_error`). The observer mode's error is at the working resolution over
        the evaluation mask, which a grid cannot resolve; ``info["observer_grid_error"]`` is the observer's grid
        under this measure."""
        return float(relative_error(estimate, truth))

