"""Record one episode as an animation: the camera's view (features and their desired positions drawn on it) next to
an external view of the arm (for the SLAM environment, whose info has ``landmarks_seen``: the camera's view with the
measured markers circled next to a top view of the floor with the true and estimated landmarks, their covariance
ellipses and the true and estimated paths, :func:`slam_top_view`).

The camera's view is ``env.unwrapped.sim.render(camera, env.unwrapped.robot.camera_pose())`` with the env's camera
(scaled by ``scale``, intrinsics scaled with it); the measured features ``info["features"]`` (green discs) and the
desired ones ``info["desired_features"]`` (red crosses), normalized coordinates, are drawn at
``camera.normalized_to_pixel``. The external view is ``env.unwrapped.sim.render_external(width, height)``.

Formats: ``.gif`` (Pillow); ``.mp4`` through OpenCV's video writer, only if it can encode here; otherwise a
ValueError is raised before anything is rendered.
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from agents.envs import check_env_id, make_env
from agents.evaluate import episode_metrics, point_features, run_episode
from agents.policies import load_policy
from vsenvs._checks import check_int

__all__ = ["VIDEO_FORMATS", "check_video_path", "draw_features", "draw_landmarks", "slam_top_view", "side_by_side",
           "record_episode"]

VIDEO_FORMATS: tuple[str, ...] = ("gif", "mp4")


def _mp4_available() -> bool:
    try:
        import cv2
    except ImportError:
        return False
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "probe.mp4")
        writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (64, 48))
        if not writer.isOpened():
            return False
        writer.write(np.zeros((48, 64, 3), dtype=np.uint8))
        writer.release()
        return Path(path).is_file() and Path(path).stat().st_size > 0


def check_video_path(out: str | Path) -> str:
    """The format of an output path (``"gif"`` or ``"mp4"``); ValueError for another suffix, or for ``.mp4`` when
    no encoder is available (then use ``.gif``)."""
    suffix = Path(out).suffix.lower().lstrip(".")
    if suffix not in VIDEO_FORMATS:
        raise ValueError(f"out must end with one of {', '.join('.' + f for f in VIDEO_FORMATS)}; got {str(out)!r}")
    if suffix == "mp4" and not _mp4_available():
        raise ValueError("out: no MP4 encoder is available here (OpenCV's video writer cannot encode mp4v); "
                         "write a .gif instead")
    return suffix


def draw_features(image: np.ndarray, camera: Any, info: Mapping[str, Any]) -> np.ndarray:
    """A copy of the (H, W, 3) uint8 image with the measured features (green discs) and the desired ones (red
    crosses) of ``info`` drawn at their pixel positions (``camera.normalized_to_pixel``)."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8))
    draw = ImageDraw.Draw(img)
    r = max(2.0, image.shape[1] / 160.0)
    desired = point_features(info, "desired_features")
    if desired is not None:
        for u, v in camera.normalized_to_pixel(desired):
            draw.line([(u - 2 * r, v - 2 * r), (u + 2 * r, v + 2 * r)], fill=(220, 0, 0), width=2)
            draw.line([(u - 2 * r, v + 2 * r), (u + 2 * r, v - 2 * r)], fill=(220, 0, 0), width=2)
    current = point_features(info, "features")
    if current is not None and np.all(np.isfinite(current)):
        for u, v in camera.normalized_to_pixel(current):
            draw.ellipse([(u - r, v - r), (u + r, v + r)], outline=(0, 160, 0), width=2)
    return np.asarray(img)


def draw_landmarks(image: np.ndarray, camera: Any, env_camera: Any, info: Mapping[str, Any]) -> np.ndarray:
    """A copy of the camera image with a green circle around each landmark marker measured at this step
    (``info["pixels"]`` in the environment camera's pixels, rescaled to ``camera``) and its id."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8))
    draw = ImageDraw.Draw(img)
    sx, sy = camera.width / env_camera.width, camera.height / env_camera.height
    r = max(4.0, image.shape[1] / 40.0)
    for i in np.flatnonzero(np.asarray(info["landmarks_visible"], dtype=bool)):
        u, v = info["pixels"][i]
        u, v = u * sx, v * sy
        draw.ellipse([(u - r, v - r), (u + r, v + r)], outline=(0, 170, 0), width=2)
        draw.text((u + r + 1, v - r), str(i), fill=(0, 120, 0))
    return np.asarray(img)


def _ellipse_points(centre: np.ndarray, cov: np.ndarray, k: float = 2.0, n: int = 36) -> np.ndarray:
    """(n, 2) points of the ``k``-sigma ellipse of a 2-D Gaussian."""
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    t = np.linspace(0.0, 2.0 * np.pi, n)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1) * (k * np.sqrt(np.maximum(vals, 0.0)))
    return centre + circle @ vecs.T


def slam_top_view(info: Mapping[str, Any], size: tuple[int, int], trail: list[np.ndarray],
                  estimate_trail: list[np.ndarray], colours: Any = None) -> np.ndarray:
    """(H, W, 3) uint8 top view of the floor for the SLAM environment: the true posts (filled discs, their marker
    colour), the estimated ones (crosses) with their 2-sigma covariance ellipses, the true (black) and estimated
    (blue, with its 2-sigma position ellipse) robot paths and poses, and the goal (red circle of radius 0.3 m).
    Axes: x to the right, y up, metres, the view fitted to the posts, the start and the goal."""
    from PIL import Image, ImageDraw

    h, w = size
    truth = np.asarray(info["true_value"], dtype=np.float64)
    est = np.asarray(info["estimate"], dtype=np.float64)
    cov = np.asarray(info["estimate_covariance"], dtype=np.float64)
    seen = np.asarray(info["landmarks_seen"], dtype=bool)
    goal = np.asarray(info["goal"], dtype=np.float64)
    posts = truth[3:].reshape(-1, 2)
    pts = np.vstack([posts, goal[None], np.zeros((1, 2)), np.asarray(trail).reshape(-1, 3)[:, :2]])
    lo, hi = pts.min(axis=0) - 0.7, pts.max(axis=0) + 0.7
    scale = min((w - 1) / (hi[0] - lo[0]), (h - 1) / (hi[1] - lo[1]))

    def px(p: np.ndarray) -> tuple[float, float]:
        return float((p[0] - lo[0]) * scale), float(h - 1 - (p[1] - lo[1]) * scale)

    img = Image.new("RGB", (w, h), (250, 250, 245))
    draw = ImageDraw.Draw(img)
    for gx in np.arange(np.ceil(lo[0]), hi[0], 1.0):  # 1 m grid
        draw.line([px((gx, lo[1])), px((gx, hi[1]))], fill=(225, 225, 220))
    for gy in np.arange(np.ceil(lo[1]), hi[1], 1.0):
        draw.line([px((lo[0], gy)), px((hi[0], gy))], fill=(225, 225, 220))
    gr = 0.3 * scale
    gu, gv = px(goal)
    draw.ellipse([(gu - gr, gv - gr), (gu + gr, gv + gr)], outline=(220, 0, 0), width=2)
    for i, m in enumerate(posts):
        colour = tuple(int(255 * c) for c in colours[i % len(colours)][:3]) if colours else (90, 90, 90)
        u, v = px(m)
        r = max(3.0, 0.08 * scale)
        draw.ellipse([(u - r, v - r), (u + r, v + r)], fill=colour)
        if seen[i]:
            e = est[3 + 2 * i:5 + 2 * i]
            ring = [px(q) for q in _ellipse_points(e, cov[3 + 2 * i:5 + 2 * i, 3 + 2 * i:5 + 2 * i])]
            draw.line(ring + ring[:1], fill=colour, width=1)
            eu, ev = px(e)
            draw.line([(eu - 4, ev - 4), (eu + 4, ev + 4)], fill=colour, width=2)
            draw.line([(eu - 4, ev + 4), (eu + 4, ev - 4)], fill=colour, width=2)
    for path, colour in ((trail, (0, 0, 0)), (estimate_trail, (30, 80, 220))):
        if len(path) > 1:
            draw.line([px(p[:2]) for p in path], fill=colour, width=2)
    ring = [px(q) for q in _ellipse_points(est[:2], cov[:2, :2])]
    draw.line(ring + ring[:1], fill=(30, 80, 220), width=1)
    for pose, colour in ((truth[:3], (0, 0, 0)), (est[:3], (30, 80, 220))):
        u, v = px(pose[:2])
        c, s = np.cos(pose[2]), np.sin(pose[2])
        tip = px(pose[:2] + 0.35 * np.array([c, s]))
        left = px(pose[:2] + 0.15 * np.array([-c - s, -s + c]))
        right = px(pose[:2] + 0.15 * np.array([-c + s, -s - c]))
        draw.polygon([tip, left, right], outline=colour, width=2)
    draw.text((4, 2), f"t = {float(info.get('time', 0.0)):.1f} s  pose err {float(info['pose_error']):.3f} m  "
                      f"map err {float(info['map_error']):.3f} m", fill=(0, 0, 0))
    return np.asarray(img)


def side_by_side(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Two (H, W, 3) images next to each other with a 2-pixel grey separator; the right one is resized to the left
    one's height."""
    from PIL import Image

    h = left.shape[0]
    if right.shape[0] != h:
        w = max(1, int(round(right.shape[1] * h / right.shape[0])))
        right = np.asarray(Image.fromarray(right).resize((w, h), Image.BILINEAR))
    separator = np.full((h, 2, 3), 128, dtype=np.uint8)
    return np.concatenate([left, separator, right], axis=1)


def _write_video(frames: list[np.ndarray], out: Path, fmt: str, fps: float) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(out, save_all=True, append_images=images[1:], duration=max(int(round(1000.0 / fps)), 20),
                       loop=0, optimize=False)
        return
    import cv2

    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
    try:
        for f in frames:
            writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    finally:
        writer.release()


def record_episode(env_id: str, policy: str, seed: int, out: str | Path, env_kwargs: Mapping[str, Any] | None = None,
                   fps: float | None = None, max_steps: int | None = None, scale: float = 0.5,
                   every: int = 1) -> dict[str, Any]:
    """Play one episode of ``policy`` from ``reset(seed=seed)`` and write it to ``out`` (.gif or .mp4).

    Args:
        env_id: one of :data:`vsenvs.ENV_IDS`.
        policy: a policy spec (:mod:`agents.policies`).
        seed: the reset seed.
        out: output file; its suffix picks the format.
        env_kwargs: environment arguments.
        fps: frames per second (default: real time, ``1 / (dt * every)``).
        max_steps: stop after this many steps (default: the episode's end).
        scale: size of each view relative to the env camera's image (0 < scale <= 2).
        every: keep one frame in ``every`` steps.

    Returns:
        ``{"path", "frames", "steps", "metrics"}`` (the episode's metrics as in :mod:`agents.evaluate`).

    Raises:
        ValueError: a bad format or missing encoder, env id, env kwarg, policy spec or model file, before rendering.
    """
    fmt = check_video_path(out)
    check_env_id(env_id)
    if not (0.0 < float(scale) <= 2.0):
        raise ValueError(f"scale must be in (0, 2], got {scale!r}")
    check_int("every", every, minimum=1)
    env = make_env(env_id, env_kwargs)
    try:
        pol = load_policy(policy, env)
        base = env.unwrapped
        cam = base.camera
        if scale != 1.0:
            cam = cam.scaled(width=max(36, int(round(cam.width * scale))),
                             height=max(36, int(round(cam.height * scale))))
        frames: list[np.ndarray] = []
        count = [0]
        trails: tuple[list[np.ndarray], list[np.ndarray]] = ([], [])

        def on_step(obs: Any, info: dict[str, Any], action: np.ndarray | None) -> None:
            k = count[0]
            count[0] += 1
            if "landmarks_seen" in info:  # the SLAM environment: camera view + top view of the floor
                trails[0].append(np.array(info["true_value"][:3]))
                trails[1].append(np.array(info["estimate"][:3]))
                if k % every:
                    return
                view = draw_landmarks(base.sim.render(cam, base.robot.camera_pose()), cam, base.camera, info)
                top = slam_top_view(info, (cam.height, int(round(cam.height * 1.4))), trails[0], trails[1],
                                    getattr(base, "landmark_colours", None))
                frames.append(side_by_side(view, top))
                return
            if k % every:
                return
            view = draw_features(base.sim.render(cam, base.robot.camera_pose()), cam, info)
            view_pose = getattr(base, "external_view_pose", None)  # an env whose scene is not the arm's
            external = base.sim.render_external(cam.width, cam.height,
                                                wMc_view=None if view_pose is None else view_pose())
            frames.append(side_by_side(view, external))

        record = run_episode(env, pol, int(seed), max_steps=max_steps, on_step=on_step)
        metrics = episode_metrics(record, float(base.dt), float(getattr(base, "task_tolerance", np.nan)),
                                  float(getattr(base, "estimation_tolerance", np.nan)),
                                  len(record.desired_features) > 0)
        rate = float(fps) if fps is not None else 1.0 / (float(base.dt) * every)
    finally:
        env.close()
    _write_video(frames, Path(out), fmt, rate)
    return {"path": str(out), "frames": len(frames), "steps": len(record.reward), "metrics": metrics}
