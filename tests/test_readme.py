"""The README quotes what the code says: environment tables, the two commands, the CI entry."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from vsenvs.registry import ids_of_version

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
from env_tables import doc_sections, env_doc  # noqa: E402

README = (ROOT / "README.md").read_text()


@pytest.mark.parametrize("env_id", ids_of_version(0))  # a -v1 id shares its class, hence its docstring
def test_readme_quotes_each_environment_docstring(env_id: str) -> None:
    sections = doc_sections(env_doc(env_id))
    assert f"### `{env_id}`" in README
    for title, body in sections.items():
        if title.startswith(("Observation space", "Rewards", "Episode end", "Action space")):
            assert body in README, f"README is missing the {title!r} section of {env_id}"


def test_readme_states_the_two_commands_and_ci_runs_the_test_one() -> None:
    assert "make train" in README and "make test" in README
    assert "make test" in (ROOT / ".ci" / "run").read_text()
