"""Consistency of ActiveSLAM's EKF-SLAM under the closed-loop baselines over the whole time limit (tools/slam_nees.py:
30 seeded runs of 300 steps patrolling between the goal and the start, ``run_to_time_limit=True``).

The default run checks the motion model against the simulator: the filter's prediction alone (fed the encoder
increments, no bearing) is consistent with the base's wheel slip. The slow tests check it in every setting, and
the target for the filter with its updates, which the measurements in docs/maths.md#ekf-slam-consistency show is not
met yet (hence the strict xfail: it fails as soon as the target is reached, so that the mark is removed)."""

from __future__ import annotations

import itertools

import pytest
from scipy.stats import chi2

from tools.slam_nees import PLANNERS, band, consistency

SEEDS = range(2000, 2030)
NOISES = (0.025, 0.05, 0.1)  # half, default and twice the default odometry noise


def test_band_is_the_chi_square_interval_of_the_average() -> None:
    lo, hi = band(3, 30)
    assert (float(lo), float(hi)) == pytest.approx((chi2.ppf(0.025, 90) / 30, chi2.ppf(0.975, 90) / 30))
    assert (float(lo), float(hi)) == pytest.approx((2.188, 3.938), abs=1e-3)


def test_the_motion_model_is_consistent_over_the_whole_patrol() -> None:
    """The pose NEES of the prediction alone, averaged over 30 runs of 300 steps of go-to-goal at the default noise,
    lies inside the 95 % band at >= 85 % of the steps and has a median near 3: the filter's Q, discretisation and
    odometry input are the simulator's (the runs all last the 300 steps, or patrol_run raises)."""
    r = consistency("go-to-goal", 0.05, "ekf", SEEDS)
    assert r["prediction_inside"] >= 0.85, r["prediction_inside"]
    assert 2.4 <= r["prediction_median"] <= 3.6, r["prediction_median"]
    assert r["pose_curve"].shape == (300,)


@pytest.mark.slow
@pytest.mark.parametrize("noise, planner", list(itertools.product(NOISES, PLANNERS)))
def test_the_motion_model_is_consistent_in_every_setting(noise: float, planner: str) -> None:
    """As above in every setting (measured 86-99 %: at twice the noise the heading's spread makes the prediction's
    own linearisation show, median 3.4-3.5)."""
    r = consistency(planner, noise, "dd-ekf", SEEDS)
    assert r["prediction_inside"] >= 0.8, r["prediction_inside"]


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="measured (docs/maths.md#ekf-slam-consistency): no filter of SLAM_FILTERS "
                   "yet keeps the pose and map NEES inside their bands at 80 % of the steps under every planner and "
                   "noise (dwa, the map under go-to-goal)")
def test_the_target_in_every_setting() -> None:
    """The target: the pose NEES (averaged over 30 runs) and the pooled map NEES inside their 95 % bands at >= 80 %
    of the 300 steps, at half, once and twice the default odometry noise, under each planner, for the best filter
    measured (``dd-ekf``)."""
    missed = {}
    for noise, planner in itertools.product(NOISES, PLANNERS):
        r = consistency(planner, noise, "dd-ekf", SEEDS)
        if r["pose_inside"] < 0.8 or r["map_inside"] < 0.8:
            missed[noise, planner] = (r["pose_inside"], r["map_inside"])
    assert not missed, missed
