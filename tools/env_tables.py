"""Print the README's environment section from the environments' docstrings (the README must quote them).

    python tools/env_tables.py > envs.md   # then paste it over the tables in README.md

tests/test_readme.py checks that every environment's observation table and reward text appear in README.md.
"""

from __future__ import annotations

import importlib
import re
import textwrap

import gymnasium as gym

from baselines import default_baselines
from vsenvs.registry import env_spec, ids_of_version

SECTIONS = ("Action space", "Observation space", "Rewards", "Starting state", "Episode end", "Version history")


def env_doc(env_id: str) -> str:
    """The dedented docstring of the class registered under ``env_id``."""
    module, cls = gym.spec(env_id).entry_point.split(":")
    return textwrap.dedent("    " + getattr(importlib.import_module(module), cls).__doc__.strip())


def doc_sections(doc: str) -> dict[str, str]:
    """``{title: body}`` of the ``## title`` sections of a docstring."""
    return {k: v.strip() for k, v in re.findall(r"^## (.+?)\n(.*?)(?=^## |\Z)", doc, re.M | re.S)}


def main() -> None:
    # one row and one section per environment, under its v0 id: its -v1 id runs the same class (the version
    # history section says what v1 changes)
    out = ["| id | the agent must | estimated | steps | baselines |", "|---|---|---|---:|---|"]
    for env_id in ids_of_version(0):
        first = env_doc(env_id).splitlines()[0].strip()
        specs = ", ".join(f"`{b}`" for b in default_baselines(env_id))
        spec = env_spec(env_id)
        out.append(f"| `{env_id}` | {first} | {spec.estimated} | {spec.max_episode_steps} | {specs} |")
    out.append("")
    out.append("Every id also exists as `-v1` (the same environment with the success-aligned rewards, "
               "docs/environments.md#v1-rewards); `vsenvs.ENV_IDS` lists both.")
    out.append("")
    for env_id in ids_of_version(0):
        doc = env_doc(env_id)
        out += [f"### `{env_id}`", "", doc.splitlines()[0].strip(), ""]
        for title, body in doc_sections(doc).items():
            if title.startswith(SECTIONS):
                out += [f"**{title}.**", "", body, ""]
    print("\n".join(out))


if __name__ == "__main__":
    main()
