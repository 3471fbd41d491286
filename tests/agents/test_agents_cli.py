"""The ``vsenvs`` command: help, list, record."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

import agents.record as record
import vsenvs
from agents.cli import main
from vsenvs.camera import PinholeCamera


def test_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for command in ("list", "bench", "report", "record", "speed", "train"):
        assert command in out


def test_no_arguments_prints_the_help(capsys):
    assert main([]) == 0
    assert "usage: vsenvs" in capsys.readouterr().out


def test_list_prints_every_environment_and_baseline(capsys):
    import baselines

    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    for env_id in vsenvs.ENV_IDS:
        assert sum(line.split()[0] == env_id for line in lines if line.strip()) == 1
    for name in baselines.BASELINES:
        assert sum(line.split()[0] == name for line in lines if line.strip()) == 1


def test_plain_text_renders_docstring_markup():
    from agents.cli import _plain_text

    assert _plain_text(":func:`~agents.train.train` reads ``n_timesteps`` of :data:`ENV_IDS`, **once**.") == \
        "train reads n_timesteps of ENV_IDS, once."
    assert _plain_text(":class:`vsenvs.camera.PinholeCamera` and `K`; (s - s*)") == \
        "vsenvs.camera.PinholeCamera and K; (s - s*)"
    assert _plain_text("a line cut inside ``a literal .") == "a line cut inside a literal ."


def test_list_prints_plain_text(capsys):
    """The real docstrings of every registered environment and baseline (some hold literals, roles and bold): no
    markup reaches the terminal, and the words stay."""
    import re

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "`" not in out and "**" not in out
    assert not re.search(r":[a-z]+:\S", out)
    assert "Reach the visual goal of IBVSReach and finish" in out  # **and** rendered as its word
    assert "(go_to_goal)" in out  # :func:`go_to_goal`


def test_record_writes_a_gif_with_both_views(tmp_path, capsys):
    out = tmp_path / "ep.gif"
    assert main(["record", "--env", "vsenvs/IBVSReach-v0", "--policy", "ibvs:interaction=mean", "--seed", "0",
                 "--out", str(out), "--max-steps", "3", "--scale", "0.25", "--env-kwargs", "robot=free"]) == 0
    gif = Image.open(out)
    assert gif.n_frames == 4  # the reset frame and 3 steps
    assert gif.size == (160 + 2 + 160, 120)  # camera view, separator, external view at the same height
    assert "4 frames, 3 steps" in capsys.readouterr().out


def test_record_slam_shows_the_camera_view_next_to_a_top_view_of_the_map(tmp_path, capsys):
    out = tmp_path / "slam.gif"
    assert main(["record", "--env", "vsenvs/ActiveSLAM-v0", "--policy", "go-to-goal", "--seed", "0",
                 "--out", str(out), "--max-steps", "3", "--scale", "0.25"]) == 0
    gif = Image.open(out)
    assert gif.n_frames == 4
    assert gif.size == (160 + 2 + round(120 * 1.4), 120)  # camera view, separator, top view (1.4 x its height)
    frame = np.asarray(gif.convert("RGB"))
    top = frame[:, 162:]
    assert (np.abs(top.astype(int) - [250, 250, 245]).sum(axis=2) > 60).mean() > 0.01  # posts, ellipses, paths
    assert "4 frames, 3 steps" in capsys.readouterr().out


def test_slam_top_view_draws_the_true_and_estimated_landmarks():
    info = {"true_value": np.array([0.0, 0.0, 0.0, 2.0, 1.0, 3.0, -1.0]), "estimate": np.array(
        [0.05, 0.0, 0.0, 2.2, 1.1, 0.0, 0.0]), "estimate_covariance": np.diag([0.01, 0.01, 0.001, 0.04, 0.02, 1e6,
                                                                                1e6]),
        "landmarks_seen": np.array([True, False]), "goal": np.array([4.0, 0.0]), "pose_error": 0.05,
        "map_error": 0.6, "time": 1.0}
    img = record.slam_top_view(info, (120, 168), [np.zeros(3)], [np.zeros(3)], [(1.0, 0.0, 0.0, 1.0),
                                                                                 (0.0, 0.0, 1.0, 1.0)])
    assert img.shape == (120, 168, 3)
    red = (img[..., 0] > 200) & (img[..., 1] < 80) & (img[..., 2] < 80)
    blue = (img[..., 2] > 200) & (img[..., 0] < 80) & (img[..., 1] < 80)
    assert red.sum() > 10 and blue.sum() > 5  # post 0 (seen: disc, cross, ellipse) and post 1 (disc only)


def test_draw_features_marks_the_pixels_of_the_features():
    cam = PinholeCamera.default().scaled(160, 120)
    img = np.full((120, 160, 3), 255, dtype=np.uint8)
    info = {"features": np.array([0.0, 0.0, 0.2, 0.1]), "desired_features": np.array([-0.2, -0.1, 0.3, 0.2]),
            "depths": np.array([0.5, 0.5])}
    drawn = record.draw_features(img, cam, info)
    assert drawn.shape == img.shape and np.all(img == 255)  # the input is not modified
    for xy, colour in (((0.0, 0.0), 1), ((-0.2, -0.1), 0)):
        u, v = cam.normalized_to_pixel(np.array(xy))
        patch = drawn[int(v) - 4:int(v) + 5, int(u) - 4:int(u) + 5].astype(int)
        # green discs for the measured features, red crosses for the desired ones
        assert np.any(patch[..., colour] > patch[..., 2] + 100)
    far = drawn[100:, :20]
    assert np.all(far == 255)


def test_unknown_video_format_fails_before_rendering(tmp_path, monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(record, "make_env", lambda *a, **k: calls.append(a))
    with pytest.raises(SystemExit) as exc:
        main(["record", "--env", "vsenvs/PointDepth-v0", "--policy", "random", "--out", str(tmp_path / "x.avi")])
    assert exc.value.code == 2
    assert ".gif, .mp4" in capsys.readouterr().err
    assert calls == [] and list(tmp_path.iterdir()) == []


def test_mp4_without_an_encoder_fails_before_rendering(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(record, "_mp4_available", lambda: False)
    monkeypatch.setattr(record, "make_env", lambda *a, **k: calls.append(a))
    with pytest.raises(ValueError, match="no MP4 encoder"):
        record.record_episode("vsenvs/PointDepth-v0", "random", 0, tmp_path / "x.mp4")
    assert calls == [] and list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not record._mp4_available(), reason="no MP4 encoder in this OpenCV build")
def test_record_writes_an_mp4_when_an_encoder_exists(tmp_path):
    import cv2

    out = tmp_path / "ep.mp4"
    info = record.record_episode("vsenvs/PointDepth-v0", "active-sfm", 1, out, env_kwargs={"robot": "free"},
                                 max_steps=2, scale=0.25)
    assert info["frames"] == 3
    cap = cv2.VideoCapture(str(out))
    try:
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 3
        assert int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) == 160 + 2 + 160
    finally:
        cap.release()


def test_record_shows_the_mobile_base(tmp_path):
    """The external view of MobileServo follows the base (the env's ``external_view_pose``): the Husky is in it."""
    out = tmp_path / "mobile.gif"
    assert main(["record", "--env", "vsenvs/MobileServo-v0", "--policy", "mobile-ibvs", "--seed", "0",
                 "--out", str(out), "--max-steps", "2", "--scale", "0.25"]) == 0
    gif = Image.open(out)
    assert gif.n_frames == 3
    frame = np.asarray(gif.convert("RGB"))
    external = frame[:, 160 + 2:]
    # the Husky's yellow deck (R, G high, B low) is in the external view
    assert np.sum((external[..., 0] > 150) & (external[..., 1] > 150) & (external[..., 2] < 80)) > 20
