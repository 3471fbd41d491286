"""The learned-perception summary: the agent mode's series read at the instants its estimates refer to, so that the
law predicting the observer's estimate has the observer's errors at every time; the README's table is the rendering
of the committed summary."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from agents.evaluate import evaluate
from agents.perception import TIMES, _row, episode_rows, perception_table

ROOT = Path(__file__).resolve().parents[2]
SUMMARY = ROOT / "benchmarks" / "results" / "learned-perception.json"


def test_the_agent_modes_law_predicting_the_observer_has_the_observers_errors() -> None:
    kwargs = {"robot": "free"}
    plain = evaluate("vsenvs/PointDepth-v0", ["active-sfm"], episodes=3, seed=1000, env_kwargs=kwargs,
                     progress=False)
    agent = evaluate("vsenvs/PointDepth-v0", ["active-sfm"], episodes=3, seed=1000,
                     env_kwargs={**kwargs, "estimator": "agent"}, progress=False)
    rows_plain = episode_rows(plain, "active-sfm", agent=False)
    rows_agent = episode_rows(agent, "active-sfm", agent=True)
    for p, a in zip(rows_plain, rows_agent):
        n = a["time"].size  # the agent episode runs one step longer (its success comes a step later)
        np.testing.assert_array_equal(a["time"], p["time"][:n])
        np.testing.assert_allclose(a["error"][:p["error"].size - 1], p["error"][: n][:p["error"].size - 1],
                                   rtol=1e-5, atol=1e-7)  # the float32 flat action's rounding
    r_plain, r_agent = _row("p", "", rows_plain, 0.02), _row("a", "", rows_agent, 0.02)
    for t in TIMES:
        np.testing.assert_allclose(r_agent["error_at"][f"{t:g}"], r_plain["error_at"][f"{t:g}"], rtol=1e-4,
                                   atol=1e-6)
    assert r_agent["time_to_tolerance"] == pytest.approx(r_plain["time_to_tolerance"], abs=0.041)
    assert r_agent["success_rate"] == r_plain["success_rate"] == 1.0


def test_time_to_tolerance_is_never_when_an_episode_ends_above_it() -> None:
    episodes = [{"time": np.arange(4) * 0.1, "error": np.array([1.0, 0.5, 0.01, 0.01]), "success": True},
                {"time": np.arange(3) * 0.1, "error": np.array([1.0, 0.5, 0.3]), "success": False},
                {"time": np.arange(3) * 0.1, "error": np.array([1.0, 0.01, 0.3]), "success": False}]
    row = _row("x", "", episodes, 0.02)
    assert row["time_to_tolerance"][0] == math.inf  # 2 of 3 never converge: the median is never
    assert row["error_at"]["0.2"] == [0.3, pytest.approx(0.155), 0.3]  # held values at 0.2 s: 0.01, 0.3, 0.3
    assert row["success_rate"] == pytest.approx(1 / 3)


@pytest.mark.skipif(not SUMMARY.is_file(), reason="no committed learned-perception run")
def test_readme_holds_the_table_of_the_committed_summary() -> None:
    summary = json.loads(SUMMARY.read_text(encoding="utf-8"))
    table = perception_table(summary)
    assert table in (ROOT / "README.md").read_text(encoding="utf-8"), \
        "README's learned-perception table differs: python tools/perception_table.py"
    assert table in (ROOT / "docs" / "learned-perception.md").read_text(encoding="utf-8")
