"""The report is written atomically: a failure mid-way leaves the old report intact and no partial files."""

from __future__ import annotations

import copy

import pytest

import agents.report as report
from agents.evaluate import evaluate


@pytest.fixture(scope="module")
def results():
    return evaluate("vsenvs/PointDepth-v0", ["active-sfm", "constant-velocity"], episodes=2, seed=3,
                    env_kwargs={"robot": "free"}, progress=False)


def _snapshot(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_plot_that_raises_leaves_the_old_report_intact(tmp_path, results):
    target = report.write_report(results, tmp_path / "rep")
    before = _snapshot(target)
    broken = copy.deepcopy(results)
    broken["series"]["active-sfm"]["representative"]["image_points"] = [[0.1, 0.2, 0.3]]  # odd: not (x, y) pairs
    with pytest.raises(ValueError, match="image_points of 'active-sfm'"):
        report.write_report(broken, target)
    assert _snapshot(target) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]  # no staging folder left behind


def test_a_writer_failing_after_other_files_were_written_leaves_the_old_report(tmp_path, results, monkeypatch):
    target = report.write_report(results, tmp_path / "rep")
    before = _snapshot(target)
    written = []
    real_csv = report.write_csv

    def csv_then_record(res, path):
        real_csv(res, path)
        written.append(path)

    def failing_html(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(report, "write_csv", csv_then_record)
    monkeypatch.setattr(report, "render_html", failing_html)
    changed = copy.deepcopy(results)
    changed["metadata"]["command"] = "a different run"
    with pytest.raises(RuntimeError, match="disk full"):
        report.write_report(changed, target)
    assert written and not written[0].exists()  # the new episodes.csv was written, then discarded with its folder
    assert _snapshot(target) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_a_failed_first_write_leaves_no_report_at_all(tmp_path, results, monkeypatch):
    monkeypatch.setattr(report, "render_markdown", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("boom")))
    with pytest.raises(RuntimeError, match="boom"):
        report.write_report(results, tmp_path / "rep")
    assert list(tmp_path.iterdir()) == []


def test_a_successful_rewrite_replaces_every_file(tmp_path, results):
    target = report.write_report(results, tmp_path / "rep")
    changed = copy.deepcopy(results)
    changed["metadata"]["command"] = "second run"
    report.write_report(changed, target)
    assert "second run" in (target / "report.md").read_text()
    assert "second run" in (target / "results.json").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_refuses_to_replace_a_folder_that_is_not_a_report(tmp_path, results):
    other = tmp_path / "data"
    other.mkdir()
    (other / "precious.txt").write_text("keep")
    with pytest.raises(ValueError, match="not a report"):
        report.write_report(results, other)
    assert (other / "precious.txt").read_text() == "keep"
