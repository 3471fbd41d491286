"""PhotometricServo-v0: reach the pose of a desired image of a textured plane from the image alone."""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
import numpy as np

from vsenvs._checks import as_array, check_int, check_size
from vsenvs.camera import PinholeCamera
from vsenvs.envs.base import Measurement, VisualServoEnv
from vsenvs.geometry import check_pose, exp_so3, homogeneous, inverse
from vsenvs.sim.textures import procedural_texture

__all__ = ["PhotometricServoEnv", "VISP_CAMERA", "DEFAULT_CDMO", "PLANE_SIZE", "GRID", "coarse_grid", "pose_error",
           "texture_scales"]

#: The camera of ViSP's photometric visual servoing example: 320 x 240, f = 870 px (15.7 degrees vertically).
VISP_CAMERA = PinholeCamera(870.0, 870.0, 159.5, 119.5, 320, 240)
#: Desired pose of the plane in the camera frame: fronto-parallel, 1 m ahead (ViSP's ``cdMo``).
DEFAULT_CDMO = homogeneous(np.eye(3), [0.0, 0.0, 1.0])
#: The textured plane: 0.6 x 0.43 m (ViSP's example), centred on the target origin, in its z = 0 plane.
PLANE_SIZE = (0.6, 0.43)
#: (rows, cols) of the coarse grids of the observation.
GRID = (12, 16)


def coarse_grid(I: np.ndarray) -> np.ndarray:
    """(12, 16) means of the image I (H, W) over a grid of equal cells (``cv2.resize`` with ``INTER_AREA``)."""
    return cv2.resize(I, (GRID[1], GRID[0]), interpolation=cv2.INTER_AREA)


def pose_error(cMo: np.ndarray, cdMo: np.ndarray) -> tuple[float, float]:
    """(translation m, rotation deg) of the camera displacement ``cdMc = cdMo cMo^-1`` from its desired pose."""
    cdMc = cdMo @ inverse(cMo)
    c = float(np.clip((np.trace(cdMc[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))
    return float(np.linalg.norm(cdMc[:3, 3])), float(np.degrees(np.arccos(c)))


def texture_scales(camera: PinholeCamera, depth: float = 1.0) -> tuple[float, ...]:
    """Octave scales (m) of the plane's procedural texture for a feature camera: the finest is two pixels at
    ``depth`` (at least 2 mm), then five octaves (factor 2 each), so that the texture is band-limited at the
    resolution the photometric feature is computed at."""
    s0 = max(0.002, 2.0 * depth / min(camera.fx, camera.fy))
    return tuple(s0 * 2.0**k for k in range(6))


class PhotometricServoEnv(VisualServoEnv):
    """Bring the camera to the pose where the desired image of a textured plane was taken, from the image alone.

    ## Description

    Photometric visual servoing (Collewet and Marchand, IEEE T-RO 2011): the feature is the grey level of every
    pixel, ``s = I``, compared with the desired image ``I*`` taken at the desired pose; no feature extraction or
    matching. The scene is a textured plane of 0.6 x 0.43 m (the z = 0 plane of the target frame o, centred on its
    origin, two-sided), carrying a band-limited multi-scale procedural texture (fixed by ``texture_seed``), rendered
    by TinyRenderer under flat lighting so that brightness constancy holds. The desired pose ``cdMo`` (default: the
    plane fronto-parallel 1 m ahead, ViSP's convention) gives the desired image. The images are rendered at the
    ``feature_size`` resolution of the camera (its field of view kept); an optional global illumination change
    ``I -> clip(a I + b, 0, 255)`` is drawn per episode for the current images (the desired image is taken at
    a = 1, b = 0): the zero-mean normalised intensities are invariant to it, the raw ones are not.

    ``info`` carries, besides the common keys, ``image`` and ``desired_image`` (the (H, W) feature images, grey
    levels: what the photometric law reads), ``pose_error`` (translation m, rotation deg), ``cMo``, ``cdMo``,
    ``coverage`` (fraction of the feature image on the plane) and ``illumination`` (a, b); ``features`` and
    ``desired_features`` are the 12 x 16 cell means of the current and desired images (grey levels).

    ## Action space

    ``Box(-1, 1, (6,), float32)``: camera twist (v, w) in the camera frame, linear first; v scaled by
    ``max_linear_velocity`` (default 0.1 m/s) and limited in norm to it, w by ``max_angular_velocity`` (default
    0.5 rad/s) per component.

    ## Observation space (``obs_mode="features"``)

    | index | meaning | unit | range |
    |---|---|---|---|
    | 0 .. 191 | photometric error ``(I - I*) / 255`` averaged over a 12 x 16 grid of cells (row-major) | - | [-1, 1] |
    | 192 .. 383 | current image ``I / 255`` averaged over the same grid | - | [0, 1] |
    | 384 .. 389 | the twist applied during the last step, divided by the action scale | - | [-1, 1] |

    ``obs_mode="rgb"``: the eye-in-hand image (84 x 84 x 3 uint8 by default, with the episode's illumination);
    ``"rgb+features"``: a Dict of both.

    ## Rewards

    ``reward = sum(info["reward_terms"].values())`` with ``task = -w_t mean|I - I*| / 255`` over the feature
    pixels (border dropped), ``pose = -w_p min(t_err / 0.1 m + r_err / 10 deg, 4)`` (t_err, r_err: the camera's
    translation and rotation error from its desired pose, ``info["pose_error"]``), ``effort = -w_u |a|^2 / 6`` and
    ``visibility = -w_v`` when the plane covers less than half of the feature image. Defaults w_t = 1, w_p = 1,
    w_u = 0.01, w_v = 50.

    ## Starting state

    The camera is displaced from its desired pose by a translation of norm uniform in [0, t_max] (uniform
    direction) and a rotation of angle uniform in [0, r_max] about a uniform axis, ``initial_displacement =
    (t_max, r_max) = (0.08 m, 6 deg)``, redrawn until the plane covers 95 % of the initial image (and, on the
    Panda, the desired camera pose is reachable). The default reaches beyond the photometric law's convergence
    domain (``tools/photometric_domain.py``: every start converges after a pure translation up to 6 cm or a pure
    rotation up to 3 degrees; 60-80 % at 8 cm, 30-40 % at 6 degrees, 70 % at 5 cm with 3 degrees), where a
    learned policy can do better. ``reset(options=...)`` accepts
    ``"cMo"`` (initial pose of the target in the camera frame), ``"cdMo"`` (desired pose) and ``"illumination"``
    (``(a, b)``: the episode's gain and offset instead of a draw). A pose that leaves a corner of the plane less
    than 1 cm in front of the camera (the plane behind the camera, the camera in its plane) is refused.

    ## Episode end

    Success: the camera within 1 mm and 0.1 degree of its desired pose for 0.2 s. Failure: the plane covers less
    than half of the feature image. Truncation: 300 steps (12 s).

    ## Arguments

    The common arguments (``dt`` = 0.04 s; ``camera`` default ViSP's 320 x 240, f = 870 px; ``pixel_noise``: the
    std of Gaussian noise added to every grey level, in grey levels; ``measurement`` must be ``"image"``, its
    default here), plus ``feature_size`` ((height, width) of the images the feature is computed on, default
    (120, 160); ``None``: the camera's resolution), ``border`` (pixels dropped at each edge for the reward and
    the baselines, default ``max(3, round(10 W / 320))``, ViSP's 10 at 320 px), ``illumination`` (None, or a dict
    ``{"gain": (lo, hi), "offset": (lo, hi)}`` of uniform ranges drawn per episode), ``initial_displacement`` and
    ``texture_seed`` (default 0).

    ## Version history

    * v1 (``PhotometricServo-v1``, ``version=1``): the success-aligned rewards of ``docs/environments.md`` ("v1
      rewards"), with the dynamics, observations and success rule of v0: c = w_t + 4 w_p + w_u (5.01 by default: the
      caps of the task and pose terms); a ``success`` term ``B = c (T + 1)`` on the step that ends in success (T = 300
      steps, the registered time limit), and a loss of the target charged ``-(w_v + c n)``, n the steps it skips.
      Every other step returns a reward in ``[-c, 0]``, so a success returns at least ``B - c k >= c > 0`` and any
      other episode at most 0.
    * v0: initial version.
    """

    reward_term_names: ClassVar[tuple[str, ...]] = ("task", "pose", "effort", "visibility")
    default_reward_weights: ClassVar[dict[str, float]] = {"task": 1.0, "pose": 1.0, "effort": 0.01,
                                                          "visibility": 50.0}
    reset_options: ClassVar[tuple[str, ...]] = ("cMo", "cdMo", "illumination")
    default_max_linear_velocity: ClassVar[float] = 0.1
    default_max_angular_velocity: ClassVar[float] = 0.5
    #: success thresholds on the camera's pose error: translation (m), rotation (deg).
    success_translation: ClassVar[float] = 0.001
    success_rotation_deg: ClassVar[float] = 0.1
    #: the plane must cover at least this fraction of the feature image, else the episode fails.
    min_coverage: ClassVar[float] = 0.5

    def __init__(self, feature_size: tuple[int, int] | None = (120, 160), border: int | None = None,
                 illumination: dict[str, Any] | None = None,
                 initial_displacement: tuple[float, float] = (0.08, 6.0), texture_seed: int = 0,
                 camera: PinholeCamera | dict | None = None, measurement: str = "image", **kwargs: Any) -> None:
        self._illumination_ranges = _check_illumination(illumination)
        disp = as_array("initial_displacement", initial_displacement, (2,))
        if np.any(disp < 0.0):
            raise ValueError(f"initial_displacement must be (t_max m, r_max deg) >= 0, got {disp.tolist()}")
        self.initial_displacement = (float(disp[0]), float(disp[1]))
        self.texture_seed = check_int("texture_seed", texture_seed, minimum=0)
        super().__init__(camera=VISP_CAMERA if camera is None else camera, measurement=measurement, **kwargs)
        if self.measurement != "image":
            raise ValueError("PhotometricServo measures the image itself: measurement must be 'image', "
                             f"got {measurement!r}")
        if feature_size is None:
            self.feature_camera = self.camera
        else:
            h, w = check_size("feature_size (height, width)", feature_size, 2, minimum=36)
            self.feature_camera = self.camera.scaled(width=w, height=h)
        fc = self.feature_camera
        b = max(3, int(round(10 * fc.width / 320))) if border is None else border
        # 2 border < min(width, height) - 8: the border leaves pixels in the feature image.
        self.border = check_int("border", b, minimum=3, maximum=(min(fc.width, fc.height) - 9) // 2)
        self.plane_size = PLANE_SIZE
        scales = texture_scales(fc)
        # Texels of 1/32 of the finest scale (1/16 of a feature pixel), at most 12 million: TinyRenderer looks up
        # the nearest texel, and the law's final accuracy follows the texel size (measured: texels of 1/8 px
        # leave the law wandering at 1-7 mm from the goal, 1/16 px brings it within 1 mm).
        texel = max(scales[0] / 32.0, float(np.sqrt(PLANE_SIZE[0] * PLANE_SIZE[1] / 12e6)))
        self.texture = procedural_texture(PLANE_SIZE, seed=self.texture_seed, texel=texel, scales=scales)
        self.cdMo = DEFAULT_CDMO.copy()
        self._wMo = np.eye(4)
        self._gain, self._offset = 1.0, 0.0
        self.desired_image = np.zeros((fc.height, fc.width))
        self._image = np.zeros((fc.height, fc.width))
        self._desired_coarse = coarse_grid(self.desired_image)
        self._coverage_now = 0.0
        self._cMo_now, self._pose_error_now = np.eye(4), (0.0, 0.0)  # set by each _measure
        self._inner = (slice(self.border, fc.height - self.border), slice(self.border, fc.width - self.border))

    # ------------------------------------------------------------------ spaces
    def _feature_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n = GRID[0] * GRID[1]
        low = np.concatenate([-np.ones(n), np.zeros(n), -np.ones(6)])
        high = np.ones(2 * n + 6)
        return low, high

    # ------------------------------------------------------------------ episode
    def _draw_displacement(self) -> np.ndarray:
        """A camera displacement cdMc (4, 4): translation of norm uniform in [0, t_max], rotation of angle
        uniform in [0, r_max] deg, both about uniform directions."""
        rng = self.np_random
        t_max, r_max = self.initial_displacement
        d = rng.normal(size=3)
        d *= rng.uniform(0.0, t_max) / max(float(np.linalg.norm(d)), 1e-12)
        axis = rng.normal(size=3)
        axis *= np.radians(rng.uniform(0.0, r_max)) / max(float(np.linalg.norm(axis)), 1e-12)
        return homogeneous(exp_so3(axis), d)

    def _coverage(self, cMo: np.ndarray) -> float:
        """Fraction of the feature pixels (border dropped) whose ray meets the plane, for the pose cMo."""
        fc = self.feature_camera
        b = self.border
        u, v = np.meshgrid(np.arange(b, fc.width - b, 4.0), np.arange(b, fc.height - b, 4.0))
        d = np.stack([(u - fc.cx) / fc.fx, (v - fc.cy) / fc.fy, np.ones_like(u)], -1) @ cMo[:3, :3]
        o = -cMo[:3, :3].T @ cMo[:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -o[2] / d[..., 2]
            P = o + t[..., None] * d
            hit = (t > 0) & (np.abs(P[..., 0]) <= PLANE_SIZE[0] / 2) & (np.abs(P[..., 1]) <= PLANE_SIZE[1] / 2)
        return float(hit.mean())

    def _check_plane_in_front(self, key: str, value: object) -> np.ndarray:
        """The pose option ``key`` (a (4, 4) cMo), refused when a corner of the plane is not in front of the camera
        (depth < ``min_option_depth``): the plane behind the camera, or the camera in (or behind) its plane."""
        cMo = check_pose(f"options[{key!r}]", value)
        w, h = PLANE_SIZE[0] / 2.0, PLANE_SIZE[1] / 2.0
        corners = np.array([[-w, -h, 0.0], [w, -h, 0.0], [w, h, 0.0], [-w, h, 0.0]])
        Z = corners @ cMo[2, :3] + cMo[2, 3]
        if np.any(Z < self.min_option_depth):
            raise ValueError(f"options[{key!r}] must put the whole plane in front of the camera (every corner at Z >= "
                             f"{self.min_option_depth:g} m), got corner depths Z = {Z.tolist()} m")
        return cMo

    def _spawn(self, options: dict[str, Any]) -> None:
        self.cdMo = self._check_plane_in_front("cdMo", options["cdMo"]) if "cdMo" in options else DEFAULT_CDMO.copy()
        wMc = self.robot.camera_pose()
        if "cMo" in options:
            cMo = self._check_plane_in_front("cMo", options["cMo"])
        else:
            for _ in range(1000):
                cMo = inverse(self._draw_displacement()) @ self.cdMo
                if self._coverage(cMo) >= 0.95 and self.robot.can_reach(wMc @ cMo @ inverse(self.cdMo)):
                    break
            else:
                if "cdMo" in options:
                    raise ValueError("options['cdMo'] leaves no initial pose that sees the plane over 95 % of the "
                                     "image (and, on the Panda, a reachable desired pose) in 1000 draws")
                fc = self.feature_camera
                raise ValueError(f"camera sees the plane over 95 % of the image from none of 1000 initial poses drawn "
                                 f"around the desired pose (initial_displacement = {self.initial_displacement}): a "
                                 f"{fc.width} x {fc.height} px feature image with fx = {fc.fx:g}, fy = {fc.fy:g} px "
                                 "(and, on the Panda, a reachable desired pose): a narrower field of view, or a "
                                 "smaller initial_displacement, is needed")
        if "illumination" in options:
            ab = as_array("options['illumination']", options["illumination"], (2,))
            if ab[0] <= 0.0:
                raise ValueError(f"options['illumination'] must be (gain > 0, offset), got {ab.tolist()}")
            self._gain, self._offset = float(ab[0]), float(ab[1])
        elif self._illumination_ranges is not None:
            (g0, g1), (o0, o1) = self._illumination_ranges
            self._gain, self._offset = float(self.np_random.uniform(g0, g1)), float(self.np_random.uniform(o0, o1))
        else:
            self._gain, self._offset = 1.0, 0.0
        self._wMo = wMc @ cMo
        self.sim.add_textured_plane("plane", self._wMo, PLANE_SIZE, texture=self.texture)
        wMcd = self._wMo @ inverse(self.cdMo)
        self.desired_image = self.sim.render_luminance(self.feature_camera, wMcd, depth=False)
        self._desired_coarse = coarse_grid(self.desired_image)

    def _reset_observer(self) -> None:
        """No observer: the task is servoing."""

    def _advance(self, twist: np.ndarray) -> tuple[np.ndarray, Measurement]:
        applied = self.robot._apply(twist, self.dt)[0]
        return applied, self._measure()

    def _illuminate(self, I: np.ndarray) -> np.ndarray:
        if self._gain == 1.0 and self._offset == 0.0:
            return I
        return np.clip(self._gain * I + self._offset, 0.0, 255.0)

    def _measure(self) -> Measurement:
        fc = self.feature_camera
        I, Z = self.sim.render_luminance(fc, self.robot.camera_pose())
        I = self._illuminate(I)
        if self.pixel_noise > 0.0:
            I = np.clip(I + self.np_random.normal(0.0, self.pixel_noise, I.shape), 0.0, 255.0)
        self._image = I
        coverage = float(np.mean(Z[self._inner] < self.sim.render_far * 0.999))
        self._coverage_now = coverage
        cMo = self.cMo()
        # the pose and its error at this measurement: the success test, the reward and the info of the step read them
        self._cMo_now, self._pose_error_now = cMo, pose_error(cMo, self.cdMo)
        if cMo[2, 3] > 0.0:
            centroid = cMo[:2, 3] / cMo[2, 3]
            pixels = fc.normalized_to_pixel(centroid)[None, :]
        else:
            centroid, pixels = np.full(2, np.nan), np.zeros((0, 2))
        return Measurement(s=coarse_grid(I).reshape(-1), visible=coverage >= self.min_coverage, centroid=centroid,
                           pixels=pixels)

    # ------------------------------------------------------------------ quantities
    def cMo(self) -> np.ndarray:
        """(4, 4) true current pose of the target in the camera frame."""
        return inverse(self.robot.camera_pose()) @ self._wMo

    def image(self) -> np.ndarray:
        """(H, W) current feature image (grey levels, with the episode's illumination and noise)."""
        return self._image.copy()

    def _estimation(self) -> tuple[float, np.ndarray, np.ndarray, float]:
        return 0.0, np.zeros(0), np.zeros(0), 0.0

    def _task(self, meas: Measurement) -> tuple[float, np.ndarray]:
        err = self._image[self._inner] - self.desired_image[self._inner]
        return float(np.mean(np.abs(err)) / 255.0), self._desired_coarse.reshape(-1)

    def _success_now(self, estimation_error: float, task_error: float) -> bool:
        t, r = self._pose_error_now
        return t < self.success_translation and r < self.success_rotation_deg

    def _reward_terms(self, est_err: float, task_err: float, action: np.ndarray, visible: bool) -> dict[str, float]:
        w = self.reward_weights
        t, r = self._pose_error_now
        return {
            "task": -w["task"] * min(task_err, 1.0),
            "pose": -w["pose"] * min(t / 0.1 + r / 10.0, 4.0),
            "effort": -w["effort"] * float(action @ action) / 6.0,
            "visibility": -w["visibility"] * (0.0 if visible else 1.0),
        }

    def _worst_step_cost(self) -> float:
        """The largest cost of one step that does not fail: task capped at w_t, pose at 4 w_p, effort at w_u."""
        w = self.reward_weights
        return w["task"] + 4.0 * w["pose"] + w["effort"]

    def _feature_vector(self, meas: Measurement) -> np.ndarray:
        coarse = meas.s
        return np.concatenate([(coarse - self._desired_coarse.reshape(-1)) / 255.0, coarse / 255.0,
                               self._scaled_twist()])

    def _extra_info(self, meas: Measurement) -> dict[str, Any]:
        cMo = self._cMo_now.copy()
        t, r = self._pose_error_now
        return {"image": self._image.copy(), "desired_image": self.desired_image.copy(),
                "cMo": cMo, "cdMo": self.cdMo.copy(), "pose_error": np.array([t, r]),
                "depths": np.array([cMo[2, 3]]),
                "coverage": self._coverage_now, "illumination": np.array([self._gain, self._offset])}

    def _render_obs(self) -> np.ndarray:
        rgb = self.sim.render(self.obs_camera, self.robot.camera_pose())
        if self._gain == 1.0 and self._offset == 0.0:
            return rgb
        return np.clip(self._gain * rgb.astype(np.float64) + self._offset, 0, 255).astype(np.uint8)


def _check_illumination(illumination: dict[str, Any] | None) -> tuple[tuple[float, float], tuple[float, float]] | None:
    if illumination is None:
        return None
    if not isinstance(illumination, dict) or set(illumination) - {"gain", "offset"}:
        raise ValueError("illumination must be None or a dict with keys 'gain' and/or 'offset' (uniform ranges "
                         f"(lo, hi)), got {illumination!r}")
    gain = as_array("illumination['gain']", illumination.get("gain", (1.0, 1.0)), (2,))
    offset = as_array("illumination['offset']", illumination.get("offset", (0.0, 0.0)), (2,))
    if gain[0] <= 0.0 or gain[1] < gain[0]:
        raise ValueError(f"illumination['gain'] must be a range 0 < lo <= hi, got {gain.tolist()}")
    if offset[1] < offset[0]:
        raise ValueError(f"illumination['offset'] must be a range lo <= hi, got {offset.tolist()}")
    return (float(gain[0]), float(gain[1])), (float(offset[0]), float(offset[1]))
