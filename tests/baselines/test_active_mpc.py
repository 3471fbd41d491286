"""``active-mpc``: its predicted dynamics are the models' and the environments' (to the integration error), the
planner finds the known optimum of a one-step horizon and keeps the direction on a flat objective (the sphere),
equal seeds give identical trajectories, and bad arguments raise naming the argument."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import vsenvs  # noqa: F401
from baselines import laws, make_baseline, play_episode
from baselines.mpc import ActiveMPCPolicy
from baselines.mpc_kernels import (
    KIND_CYLINDER,
    KIND_POINTS,
    centring_omega,
    point_rates,
    radius_rates,
    rollout,
)
from vsenvs.estimators.sfm_models import CylinderModel, PerspectivePointsModel, SphereModel
from vsenvs.registry import ids_of_kind

ESTIMATION = ("PointDepth", "SphereRadius", "CylinderRadius", "PlaneStructure")


@pytest.fixture(scope="module")
def envs():
    made: dict[str, gym.Env] = {}

    def get(name: str, **kwargs) -> gym.Env:
        key = name + repr(sorted(kwargs.items()))
        if key not in made:
            made[key] = gym.make(f"vsenvs/{name}-v0", robot="free", **kwargs)
        return made[key]

    yield get
    for env in made.values():
        env.close()


def test_the_point_rates_are_the_points_model():
    rng = np.random.default_rng(0)
    model = PerspectivePointsModel(1)
    for _ in range(20):
        s = rng.uniform(-0.4, 0.4, size=(1, 2))
        chi = rng.uniform(0.5, 3.0, size=1)
        u = rng.normal(size=6)
        expected_s = model.f_s(s, u[3:]) + model.omega(s, u[:3]).T @ chi
        expected_chi = model.f_chi(s, chi, u)
        xd, yd, chid = point_rates(s[0, 0], s[0, 1], chi[0], u)
        np.testing.assert_allclose([xd, yd], expected_s, rtol=0, atol=1e-12)
        np.testing.assert_allclose([chid], expected_chi, rtol=0, atol=1e-12)


@pytest.mark.parametrize("cylinder", [False, True])
def test_the_radius_rates_are_the_sphere_and_cylinder_models(cylinder):
    rng = np.random.default_rng(1)
    model = CylinderModel() if cylinder else SphereModel()
    out = np.empty(6)
    for _ in range(20):
        s = rng.normal(size=3) * 5.0
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        chi = np.array([rng.uniform(5.0, 50.0)])
        u = rng.normal(size=6)
        meas = np.concatenate([s, a]) if cylinder else s
        expected = model.f_s(meas, u[3:]) + model.omega(meas, u[:3]).T @ chi
        radius_rates(s, chi[0], a, cylinder, u, out)
        np.testing.assert_allclose(out[:3], expected, rtol=0, atol=1e-11)
        # a direction of the scene seen from a rotating camera: a_dot = -w x a
        np.testing.assert_allclose(out[3:], -np.cross(u[3:], a) if cylinder else np.zeros(3), rtol=0, atol=1e-12)
        assert model.f_chi(meas, chi, u)[0] == 0.0


def test_the_centring_rotation_is_the_centring_law():
    rng = np.random.default_rng(2)
    w = np.empty(3)
    for _ in range(20):
        x, y, Z = rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(0.3, 2.0)
        v, gain = rng.normal(size=3) * 0.1, rng.uniform(0.0, 2.0)
        assert centring_omega(np.array([x * Z, y * Z, Z]), v, gain, w)
        np.testing.assert_allclose(w, laws.centring_rotation(x, y, Z, v, gain), rtol=1e-10, atol=1e-12)
    assert not centring_omega(np.array([0.0, 0.0, -1.0]), v, 1.0, w) and not np.any(w)


@pytest.mark.parametrize("gain", [0.0, 1.0])
@pytest.mark.parametrize("name", ["PointDepth", "SphereRadius", "CylinderRadius", "PlaneStructure"])
def test_the_prediction_with_the_true_structure_is_what_the_environment_measures(envs, name, gain):
    """Predict 12 steps from the true chi, apply the same twists (the linear velocities and the centring rotations
    of the predicted centring point) to the noiseless free camera: the measured features follow the prediction to
    the integration error."""
    env = envs(name, pixel_noise=0.0)
    policy = make_baseline("active-mpc", env)
    obs, info = env.reset(seed=3)
    truth = dict(info)
    truth["point_estimates" if "point_estimates" in info else "estimate"] = (
        1.0 / info["depths"] if name == "PlaneStructure" else info["true_value"])
    y0 = policy.state(truth)
    H = 12
    directions = np.tile([0.6, -0.3, 0.2], (H, 1)) + np.linspace(0.0, 0.5, H)[:, None] * np.array([-1.0, 1.0, 0.0])
    states = np.empty((H + 1, y0.size))
    g = np.empty(policy._n if policy._kind == KIND_POINTS else 1)
    bad = rollout(policy._kind, y0, policy._n, directions, policy.speed, policy.dt, gain, policy._bounds,
                  policy._min_distance, states, g)
    assert bad == 0
    n, c = policy._n, y0.size - 3
    w = np.zeros(3)
    for t in range(H):
        v = policy.speed * directions[t] / np.linalg.norm(directions[t])
        if gain > 0.0:
            centring_omega(states[t, c:], v, gain, w)
            assert np.linalg.norm(w) > 1e-3
        obs, _, terminated, _, info = env.step(env.unwrapped.twist_to_action(np.concatenate([v, w])))
        assert not terminated
        y = states[t + 1]
        if policy._kind == KIND_POINTS:
            predicted = y[:3 * n].reshape(n, 3)[:, :2].reshape(-1)
            np.testing.assert_allclose(info["features"], predicted, rtol=0, atol=2e-6)
        else:
            predicted = np.concatenate([y[:3], y[4:7]]) if policy._kind == KIND_CYLINDER else y[:3]
            np.testing.assert_allclose(info["features"], predicted, rtol=1e-5, atol=1e-6)


def test_a_one_step_horizon_finds_the_most_informative_direction(envs):
    """For one point at (x, y) and |v| = 1, |(x vz - vx, y vz - vy)|^2 is at most the top eigenvalue
    1 + x^2 + y^2 of A^T A, A = [[-1, 0, x], [0, -1, y]] (docs/maths.md#point-observability-maximum)."""
    env = envs("PointDepth")
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        policy = make_baseline("active-mpc:horizon=1,blocks=1,smoothness=0", env)
        policy.reset(seed=seed)
        plan, J = policy.plan(policy.state(info))
        x, y = info["features"]
        assert plan.shape == (1, 3) and abs(np.linalg.norm(plan[0]) - 1.0) < 1e-12
        assert 0.99 * (1.0 + x * x + y * y) <= J <= (1.0 + x * x + y * y) * (1.0 + 1e-12)


def test_on_the_flat_objective_of_the_sphere_it_keeps_the_direction_as_active_sfm(envs):
    """The sphere's information |v|^2 is the same for every direction: the planner keeps the current one, which is
    what active-sfm does there (its ascent direction 2 v is normal to the sphere |v| = const)."""
    env = envs("SphereRadius")
    runs = {}
    for name in ("active-mpc", "active-sfm"):
        policy = make_baseline(name, env)
        obs, info = env.reset(seed=4)
        policy.reset(seed=4)
        actions = []
        for _ in range(20):
            action, _ = policy.predict(obs, info=info)
            actions.append(action)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        runs[name] = np.array(actions)
    assert runs["active-mpc"].shape == runs["active-sfm"].shape
    np.testing.assert_allclose(runs["active-mpc"], runs["active-sfm"], rtol=0, atol=1e-6)


def test_it_estimates_the_depth_of_a_point(envs):
    env = envs("PointDepth")
    info, steps = play_episode(env, make_baseline("active-mpc", env), 0)
    assert info["is_success"] and info["estimation_error"] < 0.02 and steps < 50


def _actions(env, spec: str, seed: int, steps: int) -> tuple[np.ndarray, list[np.ndarray]]:
    policy = make_baseline(spec, env)
    obs, info = env.reset(seed=seed)
    policy.reset(seed=seed)
    actions, plans = [], []
    for _ in range(steps):
        action, _ = policy.predict(obs, info=info)
        actions.append(action)
        plans.append(policy.last_plan.copy())
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return np.array(actions), plans


def test_equal_seeds_give_identical_trajectories_and_the_seed_is_used(envs):
    env = envs("PlaneStructure")
    a1, p1 = _actions(env, "active-mpc:seed=7", 5, 15)
    a2, p2 = _actions(env, "active-mpc:seed=7", 5, 15)
    assert np.array_equal(a1, a2) and all(np.array_equal(x, y) for x, y in zip(p1, p2))
    a3, p3 = _actions(env, "active-mpc:seed=8", 5, 15)
    assert any(not np.array_equal(x, y) for x, y in zip(p1, p3))


def test_it_serves_the_estimation_ids_of_both_versions():
    expected = {i for i in ids_of_kind("estimation")}
    assert set(ActiveMPCPolicy.supported_envs) == expected
    assert {f"vsenvs/{n}-v{v}" for n in ESTIMATION for v in (0, 1)} <= expected
    env = gym.make("vsenvs/PlaneStructure-v1", robot="free")
    info, _ = play_episode(env, make_baseline("active-mpc", env), 0)
    env.close()
    assert info["is_success"]


def test_the_spec_round_trips(envs):
    env = envs("PointDepth")
    policy = make_baseline("active-mpc:horizon=5,samples=16,objective=log-det", env)
    assert (policy.horizon, policy.samples, policy.objective) == (5, 16, "log-det")
    assert policy.spec == "active-mpc:horizon=5,samples=16,objective=log-det" and not policy.oracle
    assert make_baseline(policy.spec, env).spec == policy.spec


@pytest.mark.parametrize(("spec", "message"), [
    ("active-mpc:horizon=0", r"^horizon must be an integer >= 1, got 0"),
    ("active-mpc:horizon=2.5", r"^horizon must be an integer >= 1, got 2.5"),
    ("active-mpc:horizon=x", r"^horizon must be an integer >= 1, got 'x'"),
    ("active-mpc:horizon=true", r"^horizon must be an integer >= 1, got True"),
    ("active-mpc:samples=0", r"^samples must be an integer >= 1, got 0"),
    ("active-mpc:samples=-3", r"^samples must be an integer >= 1, got -3"),
    ("active-mpc:samples=8.0", r"^samples must be an integer >= 1, got 8.0"),
    ("active-mpc:iterations=0", r"^iterations must be an integer >= 1"),
    ("active-mpc:samples=4,elites=5", r"^elites must be an integer in \[1, 4\], got 5"),
    ("active-mpc:horizon=3,blocks=4", r"^blocks must be an integer in \[1, 3\], got 4"),
    ("active-mpc:objective=trace", r"^objective must be one of"),
    ("active-mpc:horizons=3", r"has no argument 'horizons'"),
])
def test_bad_arguments_raise_naming_them(envs, spec, message):
    with pytest.raises(ValueError, match=message):
        make_baseline(spec, envs("PointDepth"))


def test_the_moment_features_of_the_plane_are_refused(envs):
    with pytest.raises(ValueError, match="features='points' only"):
        make_baseline("active-mpc", envs("PlaneStructure", features="moments"))


def test_an_unsupported_environment_is_refused():
    env = gym.make("vsenvs/IBVSReach-v0", robot="free")
    with pytest.raises(ValueError, match="does not support"):
        make_baseline("active-mpc", env)
    env.close()


def test_it_holds_its_direction_when_the_target_is_lost(envs):
    env = envs("PointDepth")
    policy = make_baseline("active-mpc", env)
    obs, info = env.reset(seed=0)
    policy.predict(obs, info=info)
    before = policy._previous.copy()
    lost = dict(info, features=np.full(2, math.nan), time=0.04)
    action, _ = policy.predict(obs, info=lost)
    np.testing.assert_allclose(action[:3] * env.unwrapped.max_linear_velocity, policy.speed * before, atol=1e-6)
