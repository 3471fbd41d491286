"""Photometric visual servoing: ViSP's Levenberg-Marquardt law on the luminance feature.

``v = -lambda (mu diag(H) + H)^-1 L^T (s - s*)``, ``H = L^T L``, with s the grey levels of the current image
(border dropped) and L the luminance interaction matrix (:mod:`vsenvs.features.luminance`) computed once at the
desired image with a constant depth (ViSP's ``photometricVisualServoingWithoutVpServo.cpp``: lambda = 30,
mu = 0.01 for the first 90 iterations then 1e-4, dt = 0.04 s, Z = 1 m; Collewet and Marchand, IEEE T-RO 2011).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from baselines._base import BaselinePolicy, choice
from vsenvs._checks import check_int, check_nonnegative, check_positive
from vsenvs.features.luminance import GRADIENT_METHODS, LuminanceFeature, feature_intensities

__all__ = ["PhotometricVSPolicy", "INTERACTIONS"]

INTERACTIONS = ("desired", "current")


class PhotometricVSPolicy(BaselinePolicy):
    """``photometric-vs``: ViSP's Levenberg-Marquardt photometric law, from the images alone.

    Reads ``info["image"]`` (the current feature image, (H, W) grey levels) and ``info["desired_image"]``, and the
    environment's ``feature_camera`` and ``border``; never the pose.

    Args:
        gain: lambda (1/s), default 30 (ViSP).
        mu: Levenberg-Marquardt damping of the first ``switch_iteration`` steps, default 0.01 (ViSP).
        mu_final: damping afterwards, default 1e-4 (ViSP: "switch to Gauss-Newton after 90 iterations").
        switch_iteration: default 90.
        interaction: ``"desired"`` (L and H computed once at the desired image, ViSP's law) or ``"current"`` (at
            the current image, every step).
        normalized: use the zero-mean normalised intensities ``(I - mean) / std`` (robust to a global affine
            illumination change) instead of the grey levels.
        depth: the constant depth Z of every pixel in L, m (default 1, ViSP's; the desired depth of the default
            scene).
        method: the gradient filter (``"visp"``, ``"scharr"``, ``"sobel"``).
    """

    name = "photometric-vs"
    kinds = ("photometric",)

    def __init__(self, env: Any, gain: float = 30.0, mu: float = 0.01, mu_final: float = 1e-4,
                 switch_iteration: int = 90, interaction: str = "desired", normalized: bool = False,
                 depth: float = 1.0, method: str = "visp") -> None:
        super().__init__(env, **self.non_default(locals()))
        self.gain = check_positive("gain", gain)
        self.mu = check_nonnegative("mu", mu)
        self.mu_final = check_nonnegative("mu_final", mu_final)
        self.switch_iteration = check_int("switch_iteration", switch_iteration, minimum=0)
        self.interaction = choice("interaction", interaction, INTERACTIONS)
        if not isinstance(normalized, (bool, np.bool_)):
            raise ValueError(f"normalized must be True or False, got {normalized!r}")
        self.normalized = bool(normalized)
        self.depth = check_positive("depth", depth)
        self.method = choice("method", method, GRADIENT_METHODS)
        self.camera = self.base.feature_camera
        self.border = int(self.base.border)
        self._reset_state()

    def _reset_state(self) -> None:
        self._iteration = 0
        self._desired_image: np.ndarray | None = None
        self._desired: LuminanceFeature | None = None
        self._L: np.ndarray | None = None
        self._H: np.ndarray | None = None

    def _feature(self, image: np.ndarray) -> LuminanceFeature:
        cam = self.camera
        return LuminanceFeature.from_image(image, cam, self.border, self.normalized, self.method)

    def twist(self, info: Mapping[str, Any]) -> np.ndarray:
        I = self._read(info, "image", (self.camera.height, self.camera.width))
        Id = self._read(info, "desired_image", (self.camera.height, self.camera.width))
        if self._desired_image is None or not np.array_equal(Id, self._desired_image):
            self._desired_image = Id.copy()
            self._desired = self._feature(Id)
            self._L = self._desired.interaction(self.depth)
            self._H = self._L.T @ self._L
        if self.interaction == "current":
            current = self._feature(I)
            e = current.error(self._desired)
            L = current.interaction(self.depth)
            H = L.T @ L
        else:  # L at the desired image: of the current image only its intensities are needed (no gradients)
            e = feature_intensities(I, self.camera, self.border, self.normalized) - self._desired.s
            L, H = self._L, self._H
        mu = self.mu if self._iteration < self.switch_iteration else self.mu_final
        self._iteration += 1
        return -self.gain * np.linalg.solve(mu * np.diag(np.diag(H)) + H, L.T @ e)
