"""Every public function that takes a pose refuses one that is not rigid (vsenvs.geometry.check_pose: R^T R = I
within 1e-6, det R = +1, last row (0, 0, 0, 1) within 1e-6), with a message naming the argument."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from baselines import laws, make_baseline
from vsenvs import geometry as g
from vsenvs.camera import PinholeCamera, gl_view_matrix
from vsenvs.envs.ibvs_reach import DEFAULT_CDMO, SQUARE_POINTS, draw_cMo
from vsenvs.envs.measure import measure_world_points, project_world_points
from vsenvs.estimators.attitude import VisualInertialObserver
from vsenvs.sim import FreeCamera, Simulation, body_motion


def _pose(angle: float = 0.3, t=(0.1, -0.2, 0.5)) -> np.ndarray:
    return g.homogeneous(g.rotation_about([1.0, 2.0, 3.0], angle), t)


def _bad_poses() -> dict[str, np.ndarray]:
    M = _pose()
    scaled, sheared, reflected, last_row, nan = (M.copy() for _ in range(5))
    scaled[:3, :3] *= 1.001
    sheared[0, 1] += 1e-4
    reflected[:3, :3] = M[:3, :3] @ np.diag([1.0, 1.0, -1.0])
    last_row[3, 2] = 1e-3
    nan[0, 0] = np.nan
    return {"scaled": scaled, "sheared": sheared, "reflection": reflected, "last row": last_row, "nan": nan,
            "shape": M[:3]}


BAD = _bad_poses()


def test_check_pose_tolerance_is_the_documented_one():
    M = _pose()
    inside, outside = M.copy(), M.copy()
    inside[:3, :3] *= 1.0 + 4e-7  # R^T R - I = 8e-7 on the diagonal
    outside[:3, :3] *= 1.0 + 6e-7  # 1.2e-6
    g.check_pose("M", inside)
    with pytest.raises(ValueError, match="M"):
        g.check_pose("M", outside)
    row = M.copy()
    row[3, 3] = 1.0 + 9e-7
    g.check_pose("M", row)
    row[3, 3] = 1.0 + 2e-6
    with pytest.raises(ValueError, match="last row"):
        g.check_pose("M", row)


@pytest.mark.parametrize("kind", sorted(BAD))
def test_check_pose_fast_path_refuses_what_the_checks_refuse(kind):
    # a float64 (4, 4) array takes the compiled fast path first: every bad pose must still raise, with the
    # message of the full checks; a good one comes back as the very array given (what as_array returns)
    M = BAD[kind]
    with pytest.raises(ValueError, match="M"):
        g.check_pose("M", M)
    good = _pose()
    assert g.check_pose("M", good) is good
    assert np.array_equal(g.check_pose("M", good.tolist()), good)
    inf = good.copy()
    inf[1, 3] = np.inf
    with pytest.raises(ValueError, match="finite"):
        g.check_pose("M", inf)


@pytest.fixture(scope="module")
def sim():
    s = Simulation()
    yield s
    s.close()


def _callers(sim: Simulation):
    camera = PinholeCamera.default()
    wP = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0]])
    rng = np.random.default_rng(0)
    free = FreeCamera(None)
    vio = VisualInertialObserver()
    M = _pose()
    return {
        "aMb": [lambda P: g.inverse(P), lambda P: g.twist_transform(P)],
        "poses[1]": [lambda P: g.compose(M, P)],
        "wMc": [lambda P: g.integrate_pose(P, np.zeros(6), 0.1), lambda P: gl_view_matrix(P),
                lambda P: camera.pybullet_view_matrix(P), lambda P: measure_world_points(camera, wP, P, 0.0, rng, 2.0),
                lambda P: project_world_points(camera, wP, P, 0.0, rng, 2.0),
                lambda P: body_motion(P, np.zeros(6), np.zeros(6), np.eye(4)),
                lambda P: sim.render(camera.scaled(width=40, height=30), P), lambda P: free.reset(wMc=P),
                lambda P: free.can_reach(P)],
        "bMc": [lambda P: body_motion(np.eye(4), np.zeros(6), np.zeros(6), P)],
        "M": [lambda P: g.log_se3(P)],
        "wMc_view": [lambda P: sim.render_external(64, 48, wMc_view=P)],
        "wMo": [lambda P: sim.add_plane("plate", P)],
        "cdMo": [lambda P: draw_cMo(rng, camera, SQUARE_POINTS, P, lambda _: True),
                 lambda P: laws.pbvs_velocity(DEFAULT_CDMO, P, 0.5)],
        "cMo": [lambda P: laws.pbvs_velocity(P, DEFAULT_CDMO, 0.5)],
        "measurement": [lambda P: vio.update(P, np.zeros(6), 0.01)],
    }


def _cases():
    return [(name, kind) for name in ("aMb", "poses[1]", "wMc", "bMc", "M", "wMc_view", "wMo", "cdMo", "cMo",
                                      "measurement") for kind in BAD]


@pytest.mark.parametrize(("name", "kind"), _cases())
def test_public_pose_arguments_must_be_rigid(sim, name, kind):
    for call in _callers(sim)[name]:
        with pytest.raises(ValueError, match=rf"{name.replace('[', '.').replace(']', '.')}"):
            call(BAD[kind])


def test_the_same_functions_accept_a_rigid_pose(sim):
    P = _pose(0.1, (0.0, 0.0, 0.0))
    P[:3, 3] = (0.3, 0.0, 0.4)
    for name, calls in _callers(sim).items():
        if name in ("wMo",):
            continue
        for call in calls:
            call(np.eye(4) if name in ("bMc", "cMo", "cdMo", "measurement") else P)


@pytest.mark.parametrize("env_id,key", [("vsenvs/IBVSReach-v0", "cMo"), ("vsenvs/IBVSReach-v0", "cdMo"),
                                        ("vsenvs/ActiveIBVS-v0", "cMo"), ("vsenvs/PlaneStructure-v0", "cMo")])
@pytest.mark.parametrize("kind", ["scaled", "reflection", "last row", "nan"])
def test_pose_reset_options_must_be_rigid(env_id, key, kind):
    env = gym.make(env_id, robot="free")
    try:
        bad = BAD[kind].copy()
        bad[:3, 3] = (0.0, 0.0, 0.5)
        with pytest.raises(ValueError, match=rf"options\['{key}'\]"):
            env.reset(seed=0, options={key: bad})
    finally:
        env.close()


def test_pbvs_estimate_pose_guess_must_be_rigid():
    env = gym.make("vsenvs/IBVSReach-v0", robot="free")
    try:
        obs, info = env.reset(seed=0)
        policy = make_baseline("pbvs", env)
        with pytest.raises(ValueError, match="guess"):
            policy.estimate_pose(info["features"], guess=BAD["scaled"])
        cMo = policy.estimate_pose(info["features"], guess=DEFAULT_CDMO)
        g.check_pose("cMo", cMo)
    finally:
        env.close()
