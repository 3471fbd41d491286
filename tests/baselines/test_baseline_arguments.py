"""Every error names the argument as the user spelled it (docs/input-policy.md): each baseline's numeric keyword
arguments (``make_baseline(name, env, **kwargs)``), fed a negative number, NaN and a string, raise a ``ValueError``
whose message starts with that argument's name (not the name of a part the baseline passes it to)."""

from __future__ import annotations

import inspect
import math
import re

import gymnasium as gym
import pytest

import vsenvs
from baselines import BASELINES, baseline_class, make_baseline
from vsenvs.registry import env_spec

BAD_VALUES = (-1, math.nan, "x")
#: the other arguments an argument needs to be used at all (constant_depth is read with depth="constant" only).
CONTEXT = {"constant_depth": {"depth": "constant"}}


def _numeric_arguments(name: str) -> list[str]:
    params = inspect.signature(baseline_class(name).__init__).parameters
    return [n for n, p in params.items() if n not in ("self", "env") and not isinstance(p.default, (str, bool))]


def _env_id(name: str) -> str:
    return (baseline_class(name).supported_envs or vsenvs.ENV_IDS)[0]


CASES = [(name, arg) for name in BASELINES for arg in _numeric_arguments(name)]


@pytest.fixture(scope="module")
def envs():
    """One environment per id, built once (robot="free" where the id supports it)."""
    made: dict[str, gym.Env] = {}

    def get(env_id: str) -> gym.Env:
        if env_id not in made:
            robots = env_spec(env_id).robots
            made[env_id] = gym.make(env_id, robot="free" if "free" in robots else robots[0])
        return made[env_id]

    yield get
    for env in made.values():
        env.close()


def test_the_audit_covers_the_baselines_that_have_numeric_arguments():
    names = {name for name, _ in CASES}
    assert names >= {"ibvs", "pbvs", "ibvs-active", "active-sfm", "dwa", "photometric-vs", "random"}
    assert ("ibvs", "gain") in CASES and ("ibvs", "constant_depth") in CASES


@pytest.mark.parametrize(("name", "arg"), CASES)
def test_a_bad_numeric_argument_of_a_baseline_raises_naming_it(envs, name, arg):
    env = envs(_env_id(name))
    for bad in BAD_VALUES:
        with pytest.raises(ValueError) as excinfo:
            make_baseline(name, env, **CONTEXT.get(arg, {}), **{arg: bad})
        assert re.match(rf"{arg}\b", str(excinfo.value)), (bad, str(excinfo.value))


@pytest.mark.parametrize("gain", [(-1.0, 0.5, 1.0), (1.0, math.nan, 1.0), ("x", 0.5, 1.0), (1.0, 2.0, 0.0),
                                  (1.0, 0.5, -3.0)])
def test_a_bad_adaptive_gain_triple_names_gain(envs, gain):
    with pytest.raises(ValueError, match=r"^gain must be .*\(l0, linf, slope0\) triple"):
        make_baseline("ibvs", envs("vsenvs/IBVSReach-v0"), gain=gain)
