"""The environment tables of README.md and docs/environments.md, generated from the registry and the docstrings.

    python tools/env_tables.py            # print both generated parts
    python tools/env_tables.py --write    # rewrite them in README.md and docs/environments.md, between their markers

README.md holds one row per environment (what the agent must do, what is estimated, steps, baselines) between
``<!-- env-table:begin -->`` and ``<!-- env-table:end -->``; docs/environments.md holds every environment's action,
observation, reward, start and end sections between ``<!-- env-sections:begin -->`` and
``<!-- env-sections:end -->``. tests/test_readme.py checks that both committed files equal what this tool writes, so
a docstring or registry change without ``--write`` fails the tests.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
import textwrap
from pathlib import Path

import gymnasium as gym

from baselines import default_baselines
from vsenvs.registry import env_spec, ids_of_version

ROOT = Path(__file__).resolve().parent.parent
SECTIONS = ("Action space", "Observation space", "Rewards", "Starting state", "Episode end", "Version history")
#: (file, marker name): the generated parts and where they live.
TARGETS = (("README.md", "env-table"), ("docs/environments.md", "env-sections"),
           ("docs/learned-perception.md", "agent-table"))


def env_doc(env_id: str) -> str:
    """The dedented docstring of the class registered under ``env_id``."""
    module, cls = gym.spec(env_id).entry_point.split(":")
    return textwrap.dedent("    " + getattr(importlib.import_module(module), cls).__doc__.strip())


def doc_sections(doc: str) -> dict[str, str]:
    """``{title: body}`` of the ``## title`` sections of a docstring."""
    return {k: v.strip() for k, v in re.findall(r"^## (.+?)\n(.*?)(?=^## |\Z)", doc, re.M | re.S)}


def env_table() -> str:
    """The README's table: one row per environment under its v0 id (the docstring's first line, the registry's
    facts); its -v1 id runs the same class (the version history section says what v1 changes)."""
    out = ["| id | the agent must | estimated | steps | baselines |", "|---|---|---|---:|---|"]
    for env_id in ids_of_version(0):
        first = env_doc(env_id).splitlines()[0].strip()
        specs = ", ".join(f"`{b}`" for b in default_baselines(env_id))
        spec = env_spec(env_id)
        out.append(f"| `{env_id}` | {first} | {spec.estimated} | {spec.max_episode_steps} | {specs} |")
    out += ["", "Every id also exists as `-v1` (the same environment with the success-aligned rewards, "
            "[docs/environments.md](docs/environments.md#v1-rewards)); `vsenvs.ENV_IDS` lists both."]
    return "\n".join(out)


def env_sections() -> str:
    """Every environment's section for docs/environments.md: its docstring's action, observation, reward, starting
    state, episode-end and version-history sections, under its v0 id, in the order of the registry."""
    out: list[str] = []
    for env_id in ids_of_version(0):
        doc = env_doc(env_id)
        out += [f"### `{env_id}`", "", doc.splitlines()[0].strip(), ""]
        for title, body in doc_sections(doc).items():
            if title.startswith(SECTIONS):
                out += [f"**{title}.**", "", body, ""]
    return "\n".join(out).rstrip("\n")


def _first_sentence(doc: str | None) -> str:
    text = " ".join((doc or "").split()).replace("``", "`")
    return text.split(". ")[0].rstrip(".") + "." if text else ""


def agent_table() -> str:
    """docs/learned-perception.md's table: for every v0 id with an estimated quantity, what the agent predicts
    (``prediction_space``, the first sentence of the environment's ``_prediction_bounds``), the size of its
    observation with ``estimator="agent"`` and what it observes beyond the measured columns of the feature vector."""
    from vsenvs.envs.prediction import AgentEstimation

    out = ["| id | prediction | size | agent observation (features) | added measurements |", "|---|---|---:|---:|---|"]
    for env_id in ids_of_version(0):
        spec = env_spec(env_id)
        if not spec.predicts:
            continue
        env = gym.make(env_id, estimator="agent", **({"robot": "free"} if "free" in spec.robots else {}))
        base = env.unwrapped
        cls = type(base)
        what = _first_sentence(cls._prediction_bounds.__doc__).removeprefix("The prediction: ")
        extra = ("none" if cls._agent_feature_bounds is AgentEstimation._agent_feature_bounds
                 else _first_sentence(cls._agent_feature_bounds.__doc__))
        out.append(f"| `{env_id}` | {what} | {base.prediction_space.shape[0]} | {env.observation_space.shape[0]} | "
                   f"{extra} |")
        env.close()
    return "\n".join(out)


GENERATORS = {"env-table": env_table, "env-sections": env_sections, "agent-table": agent_table}


def markers(name: str) -> tuple[str, str]:
    """The begin and end lines around the generated part ``name``."""
    return (f"<!-- {name}:begin (generated by python tools/env_tables.py --write; do not edit) -->",
            f"<!-- {name}:end -->")


def replace_generated(text: str, name: str, body: str) -> str:
    """``text`` with the part between the markers of ``name`` replaced by ``body``.

    Raises:
        ValueError: the markers are missing, repeated or out of order.
    """
    begin, end = markers(name)
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise ValueError(f"the file must hold the line {begin!r} once, then {end!r} once")
    head, rest = text.split(begin)
    _, tail = rest.split(end)
    return f"{head}{begin}\n{body}\n{end}{tail}"


def generated(name: str, text: str) -> str:
    """The part between the markers of ``name`` in ``text`` (without the markers)."""
    begin, end = markers(name)
    return text.split(begin, 1)[1].split(end, 1)[0].strip("\n")


def write(root: Path = ROOT) -> list[Path]:
    """Rewrite the generated parts of README.md and docs/environments.md; returns the files that changed."""
    changed = []
    for rel, name in TARGETS:
        path = root / rel
        text = path.read_text(encoding="utf-8")
        new = replace_generated(text, name, GENERATORS[name]())
        if new != text:
            path.write_text(new, encoding="utf-8")
            changed.append(path)
    return changed


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true",
                        help="rewrite the generated parts of README.md and docs/environments.md")
    args = parser.parse_args(argv)
    if args.write:
        for path in write():
            print(f"updated {path.relative_to(ROOT)}")
        return 0
    print(env_table() + "\n\n" + env_sections())
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
