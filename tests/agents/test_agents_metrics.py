"""Per-episode metrics and summary statistics, on series whose answers are known by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.evaluate import (
    EpisodeRecord,
    convergence_time,
    episode_metrics,
    error_integral,
    path_length,
    representative_episode,
)
from agents.report import format_summary, quantile

T = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]


@pytest.mark.parametrize("errors, expected", [
    ([1.0, 0.5, 0.01, 0.01, 0.01, 0.01], 0.2),       # goes below at t=0.2 and stays
    ([1.0, 0.01, 0.5, 0.01, 0.01, 0.01], 0.3),       # dips, comes back: only the final entry counts
    ([0.01] * 6, 0.0),                                # converged from the start
    ([1.0, 0.01, 0.01, 0.01, 0.01, 0.5], math.nan),   # leaves at the end: never converged
    ([1.0, 0.1, 0.05, 0.02, 0.02, 0.02], math.nan),   # exactly at the tolerance is not below it
    ([1.0, math.nan, 0.01, 0.01, 0.01, 0.01], 0.2),   # a NaN counts as not converged
])
def test_convergence_time(errors, expected):
    got = convergence_time(T, errors, 0.02)
    assert (math.isnan(got) and math.isnan(expected)) or got == pytest.approx(expected)


def test_convergence_time_of_an_exponential_decay_matches_the_closed_form():
    # e(t) = e0 exp(-t / tau) crosses tol at t* = tau ln(e0 / tol); the first sample after t* is returned.
    dt, tau, e0, tol = 0.01, 0.3, 1.0, 0.02
    t = np.arange(0, 3.0, dt)
    t_star = tau * math.log(e0 / tol)
    got = convergence_time(t, e0 * np.exp(-t / tau), tol)
    assert t_star < got <= t_star + dt + 1e-12


def test_error_integral_uses_the_post_step_samples():
    # index 0 is the reset state; sum_{k>=1} e_k dt
    assert error_integral([10.0, 1.0, 2.0, 3.0], 0.5) == pytest.approx(3.0)
    # a constant error e over T steps integrates to e T dt
    assert error_integral([0.3] * 101, 0.04) == pytest.approx(0.3 * 100 * 0.04)


def test_path_length_of_a_known_polyline():
    assert path_length([[0, 0, 0], [3, 4, 0], [3, 4, 12]]) == pytest.approx(17.0)
    assert path_length([[1, 2, 3]]) == 0.0


def _record() -> EpisodeRecord:
    rec = EpisodeRecord(seed=7)
    rec.time = [0.0, 0.1, 0.2, 0.3]
    rec.task_error = [0.4, 0.2, 0.004, 0.003]
    rec.estimation_error = [0.5, 0.1, 0.01, 0.03]
    rec.sigma_min = [0.0, 1.0, 1.0, 1.0]
    rec.visible = [True, True, False, True]
    rec.camera_position = [[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0.1, 0.1, 0.1]]
    rec.reward = [-1.0, -0.5, -0.25]
    rec.action = [[1, 0, 0, 0, 0, 0], [0, 1, 1, 0, 0, 0], [0.5, 0.5, 0.5, 0.5, 0, 0]]
    rec.success = True
    return rec


def test_episode_metrics_by_hand():
    m = episode_metrics(_record(), dt=0.1, task_tolerance=0.005, estimation_tolerance=0.02, has_task=True)
    assert m["return"] == pytest.approx(-1.75)
    assert m["success"] == 1.0
    assert m["task_time"] == pytest.approx(0.2)
    assert math.isnan(m["estimation_time"])  # 0.03 at the end: above 0.02
    assert m["final_task_error"] == pytest.approx(0.003)
    assert m["final_estimation_error"] == pytest.approx(0.03)
    assert m["task_error_integral"] == pytest.approx((0.2 + 0.004 + 0.003) * 0.1)
    assert m["estimation_error_integral"] == pytest.approx((0.1 + 0.01 + 0.03) * 0.1)
    assert m["path_length"] == pytest.approx(0.3)
    assert m["control_effort"] == pytest.approx((1 + 2 + 1) * 0.1)
    assert m["visibility_loss"] == pytest.approx(1 / 3)
    assert m["length"] == 3


def test_estimation_only_episode_has_nan_task_metrics():
    m = episode_metrics(_record(), dt=0.1, task_tolerance=0.005, estimation_tolerance=0.02, has_task=False)
    assert all(math.isnan(m[k]) for k in ("task_time", "final_task_error", "task_error_integral"))


def test_representative_episode_is_the_median_return():
    assert representative_episode([5.0, 1.0, 3.0]) == 2
    assert representative_episode([4.0, 1.0, 3.0, 2.0]) == 3  # lower middle of 1, 2, 3, 4
    assert representative_episode([float("nan"), 2.0, 1.0]) == 2  # NaN ranks lowest


def test_quantile_with_never_converged_episodes():
    inf = math.inf
    assert quantile([1.0, 2.0, 3.0], 0.5) == 2.0
    assert quantile([1.0, 2.0, 3.0, 4.0], 0.25) == pytest.approx(np.percentile([1, 2, 3, 4], 25))
    assert quantile([1.0, inf, inf], 0.5) == inf
    assert quantile([1.0, 2.0, inf], 0.5) == 2.0
    assert quantile([1.0, 2.0, 3.0, inf], 0.5) == pytest.approx(2.5)
    assert quantile([1.0, 2.0, 3.0, inf], 0.75) == inf
    assert math.isnan(quantile([], 0.5))


def test_format_summary_prints_never_and_rates():
    from agents.evaluate import METRICS

    by_key = {m.key: m for m in METRICS}
    s = {"median": math.inf, "q1": 1.5, "q3": math.inf, "n": 4, "n_valid": 1, "mean": 1.5}
    assert format_summary(s, by_key["estimation_time"]) == "never [1.500, never]"
    rate = {"median": 1.0, "q1": 0.0, "q3": 1.0, "n": 4, "n_valid": 4, "mean": 0.75}
    assert format_summary(rate, by_key["success"]) == "75 % (3/4)"
