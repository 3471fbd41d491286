"""``hybrid-vs`` (2 1/2 D visual servoing) on the real environments: the straight image line and the exponential
decay of theta u with the true depth, the 180-degree rotation about the optical axis, the PnP pipeline, bad input and
the Panda."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401
from baselines import laws, make_baseline, play_episode
from baselines.servo import HybridVSPolicy
from vsenvs.features import ctc_features, ctc_interaction, hybrid_features, hybrid_interaction
from vsenvs.geometry import exp_so3, homogeneous, inverse, rotation_about, theta_u
from vsenvs.registry import ids_of_kind

LAM = 0.5
DT = 0.01


@pytest.fixture
def reach():
    env = gym.make("vsenvs/IBVSReach-v0", robot="free", pixel_noise=0.0, dt=DT)
    yield env
    env.close()


def oracle_run(env, policy, seed: int, steps: int, options=None) -> tuple[list[dict], np.ndarray]:
    obs, info = env.reset(seed=seed, options=options)
    policy.reset()
    infos, actions = [info], []
    for _ in range(steps):
        action, _ = policy.predict(obs, info=info)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            break
    return infos, np.array(actions)


def reference(info, oP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The true reference point in c and c*, and c*Mc."""
    cMo, cdMo = info["cMo"], info["cdMo"]
    return cMo[:3, :3] @ oP + cMo[:3, 3], cdMo[:3, :3] @ oP + cdMo[:3, 3], cdMo @ inverse(cMo)


def deviation_from_chord(path: np.ndarray, start: np.ndarray, end: np.ndarray) -> float:
    """Largest distance of the points of ``path`` (K, d) from the segment start-end, over the segment's length."""
    d = end - start
    length = float(np.linalg.norm(d))
    t = np.clip((path - start) @ d / length**2, 0.0, 1.0)
    return float(np.max(np.linalg.norm(path - start - t[:, None] * d, axis=1))) / length


def log_rate(values: np.ndarray, dt: float) -> float:
    """The decay rate (1/s) of the least-squares line through log(values)."""
    t = dt * np.arange(values.size)
    return -float(np.polyfit(t, np.log(values), 1)[0])


# The discrete loop (zero-order hold, exact SE(3) integration of the free camera) turns theta by the factor
# (1 - lambda dt) per step: the fitted rate is -log(1 - lambda dt)/dt = lambda (1 + lambda dt/2 + ...), 0.25 % above
# lambda at lambda dt = 0.005. The tolerance of 1 % leaves room for that and nothing else.
RATE_TOL = 0.01


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_2_5d_oracle_straight_image_line_and_exponential_thetau(reach, seed: int) -> None:
    policy = make_baseline("hybrid-vs", reach, pose="true", gain=LAM)
    assert policy.oracle
    oP = policy.reference_point()
    infos, actions = oracle_run(reach, policy, seed, 150)
    assert len(infos) == 151 and np.max(np.abs(actions)) < 0.999  # no saturation, no early end
    geo = [reference(i, oP) for i in infos]
    image = np.array([cP[:2] / cP[2] for cP, _, _ in geo])
    goal = geo[0][1][:2] / geo[0][1][2]
    assert deviation_from_chord(image, image[0], goal) < 0.01
    # the image keeps moving towards the goal along the chord: the error shrinks at the gain's rate too
    assert abs(log_rate(np.linalg.norm(image - goal, axis=1), DT) / LAM - 1.0) < RATE_TOL
    theta = np.array([np.linalg.norm(theta_u(cdMc[:3, :3])) for _, _, cdMc in geo])
    assert theta[0] > 0.05
    assert abs(log_rate(theta, DT) / LAM - 1.0) < RATE_TOL
    log_ratio = np.abs([np.log(cP[2] / cdP[2]) for cP, cdP, _ in geo])
    assert abs(log_rate(log_ratio, DT) / LAM - 1.0) < RATE_TOL


@pytest.mark.parametrize("seed", [0, 1])
def test_ctc_oracle_straight_camera_path_and_straight_image_line(reach, seed: int) -> None:
    policy = make_baseline("hybrid-vs", reach, scheme="ctc", pose="true", gain=LAM)
    oP = policy.reference_point()
    infos, actions = oracle_run(reach, policy, seed, 150)
    assert len(infos) == 151 and np.max(np.abs(actions)) < 0.999
    geo = [reference(i, oP) for i in infos]
    centre = np.array([cdMc[:3, 3] for _, _, cdMc in geo])  # the camera centre in c*, goal at the origin
    assert deviation_from_chord(centre, centre[0], np.zeros(3)) < 0.01
    assert abs(log_rate(np.linalg.norm(centre, axis=1), DT) / LAM - 1.0) < RATE_TOL
    image = np.array([cP[:2] / cP[2] for cP, _, _ in geo])
    goal = geo[0][1][:2] / geo[0][1][2]
    assert deviation_from_chord(image, image[0], goal) < 0.01
    tu_z = np.abs([theta_u(cdMc[:3, :3])[2] for _, _, cdMc in geo])
    assert abs(log_rate(tu_z, DT) / LAM - 1.0) < RATE_TOL


@pytest.mark.parametrize("scheme", ["2.5d", "ctc"])
def test_hybrid_velocity_imposes_the_exponential_decay_of_the_error(scheme: str) -> None:
    """``L u = -lambda e`` exactly with the true depth (L invertible), recomputed from the features."""
    rng = np.random.default_rng(3)
    oP = np.array([0.01, -0.02, 0.0])
    cMo = homogeneous(exp_so3(rng.normal(size=3) * 0.4), [0.05, -0.03, 0.6])
    cdMo = homogeneous(np.eye(3), [0.0, 0.0, 0.5])
    u = laws.hybrid_velocity(cMo, cdMo, oP, 0.7, scheme)
    cP, cdP = cMo[:3, :3] @ oP + cMo[:3, 3], cdMo[:3, :3] @ oP + cdMo[:3, 3]
    cdMc = cdMo @ inverse(cMo)
    x, y, Z = cP[0] / cP[2], cP[1] / cP[2], cP[2]
    if scheme == "2.5d":
        e = hybrid_features(cP, cdMc[:3, :3]) - hybrid_features(cdP, np.eye(3))
        L = hybrid_interaction(x, y, Z, cdMc[:3, :3])
        np.testing.assert_allclose(u[3:], -0.7 * theta_u(cdMc[:3, :3]), atol=1e-12)  # w = -lambda theta u
    else:
        e = ctc_features(cP, cdMc) - ctc_features(cdP, np.eye(4))
        L = ctc_interaction(x, y, Z, cdMc[:3, :3])
        np.testing.assert_allclose(u[:3], -0.7 * cdMc[:3, :3].T @ cdMc[:3, 3], atol=1e-12)  # as PBVS (c*tc)
    np.testing.assert_allclose(L @ u, -0.7 * e, atol=1e-12)


def rotated_options() -> dict[str, np.ndarray]:
    """docs/maths.md#rotation-about-the-optical-axis: the square at Z = 0.75, the goal rotated by pi about the axis."""
    return {"cMo": homogeneous(np.eye(3), [0.0, 0.0, 0.75]),
            "cdMo": homogeneous(rotation_about("z", math.pi), [0.0, 0.0, 0.75])}


@pytest.mark.parametrize("spec", ["hybrid-vs", "hybrid-vs:pose=true", "hybrid-vs:scheme=ctc",
                                  "hybrid-vs:scheme=ctc,pose=true"])
def test_180deg_rotation_about_the_optical_axis_converges(spec: str) -> None:
    """Where IBVS with L(s) commands a pure retreat, the hybrid law commands a pure rotation about the optical axis,
    w_z = -lambda pi (either sense: theta = pi), and the episode succeeds."""
    env = gym.make("vsenvs/IBVSReach-v0", robot="free", pixel_noise=0.0)
    try:
        obs, info = env.reset(seed=0, options=rotated_options())
        ibvs = make_baseline("ibvs", env, interaction="current", depth="true", gain=0.5)
        np.testing.assert_allclose(ibvs.twist(info), [0.0, 0.0, -0.75, 0.0, 0.0, 0.0], atol=1e-9)
        policy = make_baseline(spec, env, gain=0.5)
        u = policy.twist(info)
        np.testing.assert_allclose(u[:5], 0.0, atol=1e-8)
        assert abs(u[5]) == pytest.approx(0.5 * math.pi, rel=1e-9)
        infos, _ = oracle_run(env, policy, 0, 250, rotated_options())
        assert infos[-1]["is_success"], (len(infos), infos[-1]["task_error"])
    finally:
        env.close()


def test_estimated_pose_and_depth_give_the_oracle_twist(reach) -> None:
    """Noise-free points and the observer started at the true depths: the PnP pose and the observer's depth equal
    the truth, so the non-oracle law commands the oracle's twist."""
    _, info = reach.reset(seed=5)
    _, info = reach.reset(seed=5, options={"initial_depths": info["depths"]})
    for scheme in ("2.5d", "ctc"):
        est = make_baseline("hybrid-vs", reach, scheme=scheme)
        true = make_baseline("hybrid-vs", reach, scheme=scheme, pose="true")
        assert not est.oracle and true.oracle
        np.testing.assert_allclose(est.twist(info), true.twist(info), atol=1e-6)


def test_spec_round_trip_and_environments(reach) -> None:
    policy = make_baseline("hybrid-vs:scheme=ctc,gain=0.8", reach)
    assert policy.spec == "hybrid-vs:scheme=ctc,gain=0.8"
    assert make_baseline(policy.spec, reach).spec == policy.spec
    assert make_baseline("hybrid-vs", reach).spec == "hybrid-vs"
    assert HybridVSPolicy.supported_envs == ids_of_kind("reach")
    assert set(HybridVSPolicy.supported_envs) == {"vsenvs/IBVSReach-v0", "vsenvs/ActiveIBVS-v0", "vsenvs/IBVSTrack-v0",
                                                  "vsenvs/IBVSReach-v1", "vsenvs/ActiveIBVS-v1", "vsenvs/IBVSTrack-v1"}


@pytest.mark.parametrize("kwargs, needle", [
    ({"scheme": "3d"}, r"scheme must be one of '2\.5d', 'ctc'; got '3d'"),
    ({"scheme": 2.5}, r"scheme must be one of '2\.5d', 'ctc'; got 2\.5"),
    ({"pose": "exact"}, r"pose must be one of 'true', 'estimated'; got 'exact'"),
    ({"gain": -1.0}, "gain"),
])
def test_bad_arguments_raise_listing_the_accepted_values(reach, kwargs, needle) -> None:
    with pytest.raises(ValueError, match=needle):
        make_baseline("hybrid-vs", reach, **kwargs)


def test_bad_scheme_in_a_spec_string_and_in_the_law(reach) -> None:
    with pytest.raises(ValueError, match=r"scheme must be one of '2\.5d', 'ctc'"):
        make_baseline("hybrid-vs:scheme=2.5", reach)  # parsed as the float 2.5
    with pytest.raises(ValueError, match="scheme"):
        laws.hybrid_velocity(homogeneous(np.eye(3), [0, 0, 0.6]), homogeneous(np.eye(3), [0, 0, 0.5]),
                             np.zeros(3), 1.0, "2.5D")
    with pytest.raises(ValueError, match="in front of the camera at cMo"):
        laws.hybrid_velocity(np.eye(4), homogeneous(np.eye(3), [0, 0, 0.5]), np.zeros(3), 1.0)


def test_not_for_other_environments() -> None:
    env = gym.make("vsenvs/PointDepth-v0", robot="free")
    try:
        with pytest.raises(ValueError, match="does not support"):
            make_baseline("hybrid-vs", env)
    finally:
        env.close()


def test_panda_episode_converges() -> None:
    """The default (non-oracle) law on the Panda with the default settings reaches the goal."""
    env = gym.make("vsenvs/IBVSReach-v0")
    try:
        policy = make_baseline("hybrid-vs", env)
        info, steps = play_episode(env, policy, seed=0)
        assert info["is_success"], (steps, info["task_error"])
    finally:
        env.close()
