"""Target tracking laws (docs/maths.md#moving-target): the lag of plain IBVS, PI and feed-forward, the Kalman filter."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy.stats import chi2

import vsenvs  # noqa: F401
from baselines import laws, make_baseline
from vsenvs.features import point_interaction

ID = "vsenvs/IBVSTrack-v0"
V = np.array([0.02, 0.01])  # lateral target velocity (m/s) in the target plane, aligned with the camera at the goal
Z = 0.5  # depth of the target at the goal (m)


def _steady_error(spec: str, gain: float = 1.0) -> tuple[np.ndarray, dict]:
    """Mean error s - s* (8,) over the last second of an episode at the constant velocity V, and the last info."""
    env = gym.make(ID, robot="free")
    policy = make_baseline(spec, env, gain=gain)
    obs, info = env.reset(seed=0, options={"target_velocity": V})
    policy.reset()
    errors = []
    while True:
        action, _ = policy.predict(obs, info=info)
        obs, _, terminated, truncated, info = env.step(action)
        errors.append(info["features"] - info["desired_features"])
        if terminated or truncated:
            break
    env.close()
    assert truncated and not terminated
    return np.mean(errors[-25:], axis=0), info


@pytest.mark.parametrize("gain", [1.0, 2.0])
def test_plain_ibvs_lags_by_the_target_rate_over_the_gain(gain):
    e, _ = _steady_error("ibvs:depth=true", gain)
    lag = V / (gain * Z)  # e = (de/dt) / lambda, de/dt = V / Z for each point
    assert np.allclose(e[0::2], lag[0], rtol=0.05) and np.allclose(e[1::2], lag[1], rtol=0.05)


def test_pi_and_feedforward_reach_ten_times_smaller_steady_errors():
    plain = np.linalg.norm(_steady_error("ibvs:depth=true")[0])
    for spec in ("ibvs-pi:depth=true", "ibvs-feedforward:depth=true", "ibvs-feedforward:depth=true,velocity=true"):
        e, info = _steady_error(spec)
        assert np.linalg.norm(e) < plain / 10, spec
        assert info["is_success"], spec


def test_target_image_velocity_is_the_rate_of_the_projection():
    rng = np.random.default_rng(0)
    P = rng.uniform([-0.2, -0.2, 0.4], [0.2, 0.2, 1.0], (5, 3))
    cV = rng.normal(size=3) * 0.1
    h = 1e-6
    proj = lambda Q: (Q[:, :2] / Q[:, 2:]).reshape(-1)  # noqa: E731
    fd = (proj(P + h * cV) - proj(P - h * cV)) / (2 * h)
    x, y = P[:, 0] / P[:, 2], P[:, 1] / P[:, 2]
    assert np.allclose(laws.target_image_velocity(x, y, P[:, 2], cV), fd, atol=1e-8)


def test_feedforward_with_the_exact_rate_decays_exponentially():
    rng = np.random.default_rng(1)
    x, y, Zs = rng.uniform(-0.2, 0.2, 4), rng.uniform(-0.2, 0.2, 4), rng.uniform(0.4, 1.0, 4)
    L = point_interaction(x, y, Zs)
    e = L @ rng.normal(size=6) * 0.1  # in the range of L
    b = L @ rng.normal(size=6) * 0.1
    u = laws.feedforward_velocity(L, e, b, 0.7)
    assert np.allclose(L @ u + b, -0.7 * e, atol=1e-12)
    # PI: with the integral at the target's rate, the same
    assert np.allclose(laws.pi_velocity(L, e, b, 0.7), u, atol=1e-12)
    assert np.allclose(laws.integral_update(b, e, 0.2), b + 0.2 * e)
    with pytest.raises(ValueError, match="integral"):
        laws.pi_velocity(L, e, b[:3], 0.7)
    with pytest.raises(ValueError, match="mu"):
        laws.integral_update(b, e, -1.0)


def test_kalman_filter_is_consistent_on_its_own_model():
    """NEES of the constant-velocity filter on data drawn from its model (8 components, 200 runs)."""
    rng = np.random.default_rng(0)
    M, T, dt, r, q, m = 200, 100, 0.04, 1.2e-3 ** 2, 1e-3, 8
    Q = q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
    nees = np.zeros(T)
    for _ in range(M):
        e, b = rng.normal(0, np.sqrt(r), m), rng.normal(0, 0.1, m)
        x, P = laws.cv_kalman_init(e + rng.normal(0, np.sqrt(r), m), r, 0.1)
        for k in range(T):
            if k:
                u = rng.normal(0, 0.1, m)
                w = rng.multivariate_normal([0, 0], Q, m)
                e, b = e + dt * (u + b) + w[:, 0], b + w[:, 1]
                x, P = laws.cv_kalman_predict(x, P, u, dt, q)
                x, P = laws.cv_kalman_update(x, P, e + rng.normal(0, np.sqrt(r), m), r)
            err = np.vstack([x[0] - e, x[1] - b])
            nees[k] += np.einsum("im,ij,jm->", err, np.linalg.inv(P), err) / M
    lo, hi = chi2.ppf(0.025, 2 * m * M) / M, chi2.ppf(0.975, 2 * m * M) / M
    assert np.mean((nees > lo) & (nees < hi)) >= 0.9 and lo < nees.mean() < hi


def _feedforward_nees(M: int, K: int, spec: str, **env_kwargs) -> np.ndarray:
    """(K,) NEES of ibvs-feedforward's filter state (error and target rate of each of the 8 coordinates, 16 in all)
    averaged over M seeded runs of IBVSTrack (free camera), over its first K steps."""
    nees = np.zeros((M, K))
    for seed in range(M):
        env = gym.make(ID, robot="free", **env_kwargs)
        base = env.unwrapped
        policy = make_baseline(spec, env)
        obs, info = env.reset(seed=seed)
        policy.reset()
        for k in range(K):
            action, _ = policy.predict(obs, info=info)
            x, P = policy.filter_state
            cMo = info["cMo"]
            cP = (cMo[:3, :3] @ base.model_points.T).T + cMo[:3, 3]
            s = (cP[:, :2] / cP[:, 2:]).reshape(-1)
            b = laws.target_image_velocity(s[0::2], s[1::2], cP[:, 2], info["target_velocity_camera"])
            err = np.vstack([x[0] - (s - info["desired_features"]), x[1] - b])
            nees[seed, k] = np.einsum("im,ij,jm->", err, np.linalg.inv(P), err)
            obs, _, terminated, truncated, info = env.step(action)
            assert not terminated
        env.close()
    return nees.mean(axis=0)


def _band(M: int) -> tuple[float, float]:
    return chi2.ppf(0.025, 16 * M) / M, chi2.ppf(0.975, 16 * M) / M


def test_kalman_filter_nees_in_the_chi2_band_over_the_first_second_with_q_zero():
    """The filter of ibvs-feedforward on IBVSTrack (free camera, true depths, the default constant-velocity draws,
    0.5 px of pixel noise) with q = 0 (the constant-velocity truth), 20 seeded runs: the average NEES is inside the
    two-sided 95 % chi-square band over the first second of tracking. Only there: beyond about 1.3 s the
    noise-driven rotation of the camera turns the target's velocity in the camera frame, a drift the model lacks, and
    the filter becomes overconfident (the whole episode at the defaults: the strict xfail below; docs/baselines.md)."""
    M = 20
    anees = _feedforward_nees(M, 25, "ibvs-feedforward:depth=true,process_noise=0.0", pixel_noise=0.5)
    lo, hi = _band(M)
    assert np.mean((anees > lo) & (anees < hi)) >= 0.9, anees
    assert lo < anees.mean() < hi


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="not consistent over the whole episode at the defaults: the constant-velocity "
                   "model lacks the camera's rotation of the target velocity (docs/baselines.md); remove the mark "
                   "when it passes")
def test_kalman_filter_nees_in_the_chi2_band_over_the_whole_episode_at_the_defaults():
    """The same NEES with the environment's and the baseline's defaults, over the whole episode (250 steps): inside
    the band at >= 80 % of the steps."""
    M = 20
    anees = _feedforward_nees(M, 249, "ibvs-feedforward:depth=true")
    lo, hi = _band(M)
    assert np.mean((anees > lo) & (anees < hi)) >= 0.8, anees


def test_feedforward_and_pi_refuse_bad_arguments():
    env = gym.make(ID, robot="free")
    with pytest.raises(ValueError, match="integral_gain"):
        make_baseline("ibvs-pi", env, integral_gain=-1.0)
    with pytest.raises(ValueError, match="velocity"):
        make_baseline("ibvs-feedforward", env, velocity="yes")
    with pytest.raises(ValueError, match="process_noise"):
        make_baseline("ibvs-feedforward", env, process_noise=-1.0)
    with pytest.raises(ValueError, match="measurement_noise"):
        make_baseline("ibvs-feedforward", env, measurement_noise=0.0)
    policy = make_baseline("ibvs-feedforward:velocity=true", gym.make("vsenvs/IBVSReach-v0", robot="free"))
    obs, info = policy.env.reset(seed=0)
    with pytest.raises(ValueError, match="target_velocity_camera"):
        policy.predict(obs, info=info)
    env.close()
