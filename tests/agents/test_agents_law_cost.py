"""``python -m agents.law_cost``: every policy is timed on every step of the driving policy's episodes, the first
policy's ratio to itself is 1, the table names every policy, and bad input raises before anything runs."""

from __future__ import annotations

import json

import pytest

from agents.law_cost import format_table, main, measure_step_cost


def test_the_policies_are_timed_side_by_side_on_the_same_steps():
    report = measure_step_cost("vsenvs/PointDepth-v0", ["constant-velocity", "active-mpc:horizon=2,samples=4"],
                               episodes=1, seed=0, env_kwargs={"robot": "free"})
    assert report["steps"] >= 1 and report["env_step_median_us"] > 0.0
    rows = report["policies"]
    assert list(rows) == ["constant-velocity", "active-mpc:horizon=2,samples=4"]
    assert rows["constant-velocity"]["ratio_to_first"] == 1.0
    assert all(r["median_us"] > 0.0 and r["ratio_to_env_step"] > 0.0 for r in rows.values())
    table = format_table(report)
    assert "| `active-mpc:horizon=2,samples=4` |" in table and f"{report['steps']} steps" in table


def test_the_command_writes_its_json(tmp_path, capsys):
    out = tmp_path / "cost.json"
    assert main(["--env", "vsenvs/SphereRadius-v0", "--policies", "active-sfm", "--episodes", "1",
                 "--json", str(out)]) == 0
    assert "| `active-sfm` |" in capsys.readouterr().out
    assert json.loads(out.read_text())["policies"]["active-sfm"]["ratio_to_first"] == 1.0


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"policies": []}, "^policies must name"),
    ({"policies": ["active-sfm"], "episodes": 0}, "^episodes must be"),
    ({"policies": ["active-sfm"], "seed": -1}, "^seed must be"),
    ({"policies": ["active-mpc:horizon=0"]}, "^horizon must be"),
])
def test_bad_input_raises(kwargs, message):
    with pytest.raises(ValueError, match=message):
        measure_step_cost("vsenvs/PointDepth-v0", **kwargs)
