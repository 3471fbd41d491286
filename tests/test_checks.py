"""The shared argument checks of ``vsenvs._checks``: what they accept, what they refuse, and the one message form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsenvs._checks import check_int


@pytest.mark.parametrize("value", [0, 7, -3, np.int8(5), np.int64(2**40), np.uint16(9)])
def test_check_int_accepts_python_and_numpy_integers_and_returns_a_python_int(value):
    out = check_int("count", value)
    assert type(out) is int and out == int(value)


@pytest.mark.parametrize("value", [True, False, np.bool_(True), 3.0, 2.5, math.nan, math.inf, np.float64(4.0), "3",
                                   None, [3], np.array([3]), 3 + 0j])
def test_check_int_refuses_everything_that_is_not_an_integer(value):
    with pytest.raises(ValueError) as excinfo:
        check_int("count", value)
    assert str(excinfo.value) == f"count must be an integer, got {value!r}"


@pytest.mark.parametrize(("kwargs", "value", "expected"), [
    ({"minimum": 1}, 0, "n_points must be an integer >= 1, got 0"),
    ({"maximum": 10}, 11, "n_points must be an integer <= 10, got 11"),
    ({"minimum": 0, "maximum": 10}, -1, "n_points must be an integer in [0, 10], got -1"),
    ({"minimum": 0, "maximum": 10}, 11, "n_points must be an integer in [0, 10], got 11"),
    ({"minimum": 0, "maximum": 10}, 2.0, "n_points must be an integer in [0, 10], got 2.0"),
    ({"minimum": 1}, "5", "n_points must be an integer >= 1, got '5'"),
])
def test_check_int_message_names_the_argument_the_range_and_the_value(kwargs, value, expected):
    with pytest.raises(ValueError) as excinfo:
        check_int("n_points", value, **kwargs)
    assert str(excinfo.value) == expected


def test_check_int_bounds_are_inclusive():
    assert check_int("n", 0, minimum=0, maximum=0) == 0
    assert check_int("n", np.int32(10), minimum=0, maximum=10) == 10
