"""Configuration as data: dataclass -> argparse, key=value parsing (YAML-safe), hyperparameter files."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field

import pytest
import yaml

from agents.config import (
    HYPERPARAMS_DIR,
    add_dataclass_arguments,
    dataclass_from_namespace,
    field_docs,
    load_hyperparams,
    merge_dicts,
    parse_key_values,
)
from agents.policies import ALGOS
from agents.train import TrainArgs, build_parser


@dataclass
class _Example:
    rate: float = 0.5
    """Learning rate of the example."""
    name: str | None = None
    """An optional name."""
    flag: bool = True
    """A boolean flag."""
    pairs: dict = field(default_factory=dict)
    """Key=value pairs."""
    items: list[str] | None = None
    count: int = field(default=3, metadata={"help": "How many."})


def test_field_docs_reads_the_docstring_under_each_field():
    docs = field_docs(_Example)
    assert docs["rate"] == "Learning rate of the example."
    assert docs["flag"] == "A boolean flag."
    assert docs["count"] == "How many."
    assert docs["items"] == ""


def test_every_train_argument_has_a_docstring_and_appears_in_the_help():
    docs = field_docs(TrainArgs)
    assert all(docs.values()), [k for k, v in docs.items() if not v]
    text = build_parser().format_help()
    for name, doc in docs.items():
        assert "--" + name.replace("_", "-") in text
        assert doc.split()[0] in text


def test_parser_generated_from_the_dataclass_round_trips():
    parser = argparse.ArgumentParser()
    add_dataclass_arguments(parser, _Example)
    ns = parser.parse_args(["--rate", "0.25", "--no-flag", "--pairs", "a=1", "b=[1, 2]", "c=x", "--name", "none",
                            "--items", "p", "q"])
    ex = dataclass_from_namespace(_Example, ns)
    assert ex == _Example(rate=0.25, name=None, flag=False, pairs={"a": 1, "b": [1, 2], "c": "x"}, items=["p", "q"])
    assert dataclass_from_namespace(_Example, parser.parse_args([])) == _Example()


def test_key_values_are_parsed_as_safe_yaml_never_evaluated():
    out = parse_key_values(["dt=0.02", "robot=free", "flag=true", "net=[64, 64]", "w={visibility: 50}",
                            "code=__import__('os').getcwd()", "obj=!!python/object/apply:os.getcwd []",
                            "policy_kwargs.net_arch=[8]", "policy_kwargs.activation_fn=relu", "z=none"])
    assert out["dt"] == 0.02 and out["robot"] == "free" and out["flag"] is True
    assert out["net"] == [64, 64] and out["w"] == {"visibility": 50}
    assert out["code"] == "__import__('os').getcwd()"
    assert out["obj"] == "!!python/object/apply:os.getcwd []"  # not constructed: kept as text
    assert out["policy_kwargs"] == {"net_arch": [8], "activation_fn": "relu"}
    assert out["z"] is None


@pytest.mark.parametrize("pairs, needle", [(["novalue"], "key=value"), (["=3"], "key=value"),
                                           (["a=1", "a=2"], "twice")])
def test_bad_key_values_name_the_problem(pairs, needle):
    with pytest.raises(ValueError, match=needle):
        parse_key_values(pairs, name="--env-kwargs")


def test_hyperparameter_files_are_safe_yaml_with_a_default_entry():
    for algo in ALGOS:
        text = (HYPERPARAMS_DIR / f"{algo}.yml").read_text()
        table = yaml.safe_load(text)
        assert isinstance(table["default"], dict)
        assert "n_timesteps" in table["default"]
        assert "!!" not in text


def test_load_hyperparams_merges_default_and_env_entry(tmp_path):
    (tmp_path / "ppo.yml").write_text(
        "default: {n_steps: 64, policy_kwargs: {net_arch: [8], activation_fn: tanh}}\n"
        "vsenvs/PointDepth-v0: {n_steps: 32, policy_kwargs: {net_arch: [4]}}\n")
    hp, source = load_hyperparams("ppo", "vsenvs/PointDepth-v0", tmp_path)
    assert hp == {"n_steps": 32, "policy_kwargs": {"net_arch": [4], "activation_fn": "tanh"}}
    assert source == "ppo.yml:vsenvs/PointDepth-v0"
    hp, source = load_hyperparams("ppo", "vsenvs/IBVSReach-v0", tmp_path)
    assert hp["n_steps"] == 64 and source == "ppo.yml:default"
    with pytest.raises(ValueError, match="available: ppo"):
        load_hyperparams("a2c", "vsenvs/PointDepth-v0", tmp_path)


def test_merge_dicts_does_not_modify_its_inputs():
    a = {"x": {"y": 1, "z": 2}}
    b = {"x": {"y": 3}}
    assert merge_dicts(a, b) == {"x": {"y": 3, "z": 2}}
    assert a == {"x": {"y": 1, "z": 2}} and b == {"x": {"y": 3}}
