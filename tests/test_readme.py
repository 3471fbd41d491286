"""The README is the front page and quotes what the code says: the environment table and docs/environments.md's
sections are what ``tools/env_tables.py`` generates, the default agent's baseline rows are what the evaluation
measures, the example runs, the two commands exist and CI runs the test one; and the page stays short."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from vsenvs.registry import env_spec, ids_of_version

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import env_tables  # noqa: E402
from env_tables import doc_sections, env_doc  # noqa: E402

README = (ROOT / "README.md").read_text(encoding="utf-8")
ENVIRONMENTS = (ROOT / "docs" / "environments.md").read_text(encoding="utf-8")
RESULTS = (ROOT / "docs" / "results.md").read_text(encoding="utf-8")
#: The README is a front page: everything else lives in docs/. About 300 lines; this is the hard bound.
MAX_README_LINES = 320


def test_readme_is_a_front_page() -> None:
    n = len(README.splitlines())
    assert n <= MAX_README_LINES, f"README.md has {n} lines (at most {MAX_README_LINES}): move detail into docs/"


@pytest.mark.parametrize(("rel", "name"), env_tables.TARGETS)
def test_generated_parts_equal_what_the_tool_writes(rel: str, name: str) -> None:
    text = (ROOT / rel).read_text(encoding="utf-8")
    assert env_tables.generated(name, text) == env_tables.GENERATORS[name](), (
        f"{rel} differs from the registry and the docstrings: run python tools/env_tables.py --write")


def test_readme_table_has_one_row_per_registered_id_with_its_steps() -> None:
    rows = [line for line in env_tables.generated("env-table", README).splitlines() if line.startswith("| `")]
    ids = [re.match(r"\| `([^`]+)`", row).group(1) for row in rows]
    assert ids == list(ids_of_version(0))  # one row per environment; its -v1 id is named below the table
    for env_id, row in zip(ids, rows):
        assert f" | {env_spec(env_id).max_episode_steps} | " in row


@pytest.mark.parametrize("env_id", ids_of_version(0))  # a -v1 id shares its class, hence its docstring
def test_environments_page_quotes_each_environment_docstring(env_id: str) -> None:
    sections = doc_sections(env_doc(env_id))
    assert f"### `{env_id}`" in ENVIRONMENTS
    for title, body in sections.items():
        if title.startswith(env_tables.SECTIONS):
            assert body in ENVIRONMENTS, f"docs/environments.md is missing the {title!r} section of {env_id}"


def test_replace_generated_rewrites_only_between_its_markers() -> None:
    begin, end = env_tables.markers("env-table")
    text = f"head\n{begin}\nold\n{end}\ntail\n"
    assert env_tables.replace_generated(text, "env-table", "new") == f"head\n{begin}\nnew\n{end}\ntail\n"
    assert env_tables.generated("env-table", env_tables.replace_generated(text, "env-table", "x\ny")) == "x\ny"
    for bad in ("no markers\n", f"{end}\n{begin}\n", f"{begin}\n{begin}\n{end}\n"):
        with pytest.raises(ValueError, match="must hold the line"):
            env_tables.replace_generated(bad, "env-table", "new")


def test_readme_states_the_two_commands_and_ci_runs_the_test_one() -> None:
    assert "`make train`" in README and "`make test`" in README
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()]
    assert "make test" in ci and "make test-claims" in ci
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^train: .*\n\t\$\(PY\) train\.py$", makefile, re.M)
    assert re.search(r"^test: .*\n\t\$\(PY\) -m ruff check \.\n\t\$\(PY\) -m pytest -q$", makefile, re.M)


def test_readme_example_runs_an_episode_of_the_active_law_to_success() -> None:
    code = re.search(r"^## Example\n\n```python\n(.*?)^```", README, re.M | re.S).group(1)
    assert len(code.strip().splitlines()) <= 12
    scope: dict = {}
    exec(compile(code.replace("print(", "_ = ("), "README example", "exec"), scope)  # noqa: S102
    assert scope["info"]["is_success"] and scope["terminated"] and not scope["truncated"]
    scope["env"].close()


def _default_agent_table(text: str, where: str) -> list[str]:
    header = ("| policy | success | time to estimation convergence (s) | integral of the estimation error (s) "
              "| final estimation error | camera path (m) |")
    assert text.count(header) == 1, f"{where} must hold the default agent's table once"
    lines = text[text.index(header):].splitlines()
    return lines[: next(i for i, line in enumerate(lines) if not line.startswith("|"))]


def test_default_agent_table_is_the_results_pages_and_its_baseline_rows_are_measured() -> None:
    """The README's table of `make train` is the results page's, row for row; its baseline rows are what the
    evaluation of `make train` (20 episodes from seed 1000) gives: baselines are deterministic given the seed,
    and identical across CPU types (docs/results.md#reproducibility). The trained row is not recomputed here:
    re-training takes minutes and agrees across CPU types only statistically."""
    pytest.importorskip("tqdm")
    from agents.evaluate import METRICS, evaluate
    from agents.report import format_summary, summarize
    from agents.train import TrainArgs

    table = _default_agent_table(README, "README.md")
    assert table == _default_agent_table(RESULTS, "docs/results.md")
    rows = {line.split(" | ")[0].strip("| "): line for line in table[2:]}
    assert list(rows) == ["ppo (trained)", "active-sfm", "constant-velocity", "random"]
    args = TrainArgs()
    results = evaluate(args.env, ["active-sfm", "constant-velocity", "random"], episodes=args.eval_episodes,
                       seed=args.eval_seed, progress=False)
    by_key = {m.key: m for m in METRICS}
    for label, summary in summarize(results).items():
        cells = [format_summary(summary["success"], by_key["success"]).split(" (")[0],
                 format_summary(summary["estimation_time"], by_key["estimation_time"]),
                 format_summary(summary["estimation_error_integral"], by_key["estimation_error_integral"]),
                 format_summary(summary["final_estimation_error"], by_key["final_estimation_error"]).split(" [")[0],
                 format_summary(summary["path_length"], by_key["path_length"]).split(" [")[0]]
        row = f"| {label} | " + " | ".join(cells) + " |"
        assert rows[label] == row.replace("never [never, never]", "never")  # the table writes an all-never once
