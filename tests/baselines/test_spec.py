"""Policy spec strings: parsing without eval, round trip through format_spec, errors."""

from __future__ import annotations

import pytest

from baselines import format_spec, parse_spec
from baselines.spec import parse_value


def test_parse_spec_values() -> None:
    name, kwargs = parse_spec("ibvs:interaction=mean,gain=(4,0.4,30),depth=estimated")
    assert name == "ibvs"
    assert kwargs == {"interaction": "mean", "gain": (4, 0.4, 30), "depth": "estimated"}
    assert isinstance(kwargs["gain"][0], int) and isinstance(kwargs["gain"][1], float)
    assert parse_spec("random") == ("random", {})
    assert parse_spec(" active-sfm : k2 = 1e-1 , speed=.05 ") == ("active-sfm", {"k2": 0.1, "speed": 0.05})
    _, kw = parse_spec("x:a=true,b=False,c=none,d=-3,e=(1,(2,3)),f=()")
    assert kw == {"a": True, "b": False, "c": None, "d": -3, "e": (1, (2, 3)), "f": ()}


def test_parse_value_never_evaluates() -> None:
    assert parse_value("__import__") == "__import__"
    assert parse_value("1+1") == "1+1"
    with pytest.raises(ValueError):
        parse_value("os.system('true')")


@pytest.mark.parametrize("bad", ["", ":a=1", "ibvs:gain", "ibvs:gain=(1,2", "ibvs:gain=1)", "ibvs:a=1,a=2",
                                 "ibvs:1a=2", 3])
def test_parse_spec_errors(bad) -> None:
    with pytest.raises(ValueError):
        parse_spec(bad)


@pytest.mark.parametrize("spec", ["ibvs", "ibvs:interaction=mean,gain=(4,0.4,30)", "random:seed=3",
                                  "active-sfm:direction=(1.0,0.0,-0.5),gradient=raw", "x:flag=true,z=none"])
def test_round_trip(spec: str) -> None:
    name, kwargs = parse_spec(spec)
    assert parse_spec(format_spec(name, kwargs)) == (name, kwargs)
