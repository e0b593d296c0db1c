"""The one number check (fjr_mj.numbers) behind parameters, timing and impacts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_mj.errors import ParameterError
from fjr_mj.numbers import finite, finite_tuple, is_finite


@pytest.mark.parametrize("ok", [0, 1, -3, 0.5, 1e300, np.float64(2.5)])
def test_finite_numbers_pass(ok) -> None:
    assert is_finite(ok)
    assert finite("x", ok) == float(ok)


@pytest.mark.parametrize("bad", [True, False, "1", None, math.nan, math.inf, -math.inf, [1.0]])
def test_everything_else_is_refused_with_the_settings_name(bad) -> None:
    assert not is_finite(bad)
    with pytest.raises(ParameterError, match=r"^link\[2\]\.mass: expected a finite number, got"):
        finite("link[2].mass", bad)


def test_bounds_name_the_setting() -> None:
    with pytest.raises(ParameterError, match="duration_s: expected a positive number, got 0"):
        finite("duration_s", 0, positive=True)
    with pytest.raises(ParameterError, match=r"at_s: expected a number >= 0, got -1"):
        finite("at_s", -1, nonneg=True)
    assert finite("at_s", 0, nonneg=True) == 0.0


def test_upper_bounds_name_the_setting_and_the_interval() -> None:
    with pytest.raises(ParameterError, match=r"^m: expected a number in \[0, 1\), got 1$"):
        finite("m", 1, nonneg=True, below=1)
    with pytest.raises(ParameterError, match=r"^m: expected a number in \(0, 2\], got 0$"):
        finite("m", 0, positive=True, at_most=2)
    with pytest.raises(ParameterError, match=r"^m: expected a number < 1, got 1.5$"):
        finite("m", 1.5, below=1)
    with pytest.raises(ParameterError, match=r"^m: expected a number <= 1, got 1.5$"):
        finite("m", 1.5, at_most=1)
    assert finite("m", 0, nonneg=True, below=1) == 0.0
    assert finite("m", 2, positive=True, at_most=2) == 2.0
    with pytest.raises(TypeError, match="at most one of below= and at_most="):
        finite("m", 0.5, below=1, at_most=1)


@pytest.mark.parametrize("bad", [True, "0.5", None, math.nan, math.inf])
def test_a_bounded_setting_that_is_no_number_gets_its_bounds_too(bad) -> None:
    with pytest.raises(ParameterError, match=r"^m: expected a finite number in \[0, 1\), got"):
        finite("m", bad, nonneg=True, below=1)
    with pytest.raises(ParameterError, match=r"^r: expected a finite weight > 0, got"):
        finite("r", bad, positive=True, what="weight")


def test_finite_tuple_takes_a_number_or_a_list() -> None:
    assert finite_tuple("q", 2) == (2.0,)
    assert finite_tuple("q", [1, 2.5]) == (1.0, 2.5)
    assert finite_tuple("q", np.array([1, 2])) == (1.0, 2.0)
    for bad in ([], "1", None, True, {"a": 1}, math.nan):
        with pytest.raises(
            ParameterError, match=r"^q: expected a finite number or a non-empty list of them, got"
        ):
            finite_tuple("q", bad)
    with pytest.raises(ParameterError, match=r"^q\[1\]: expected a finite number, got True"):
        finite_tuple("q", [1, True])
    with pytest.raises(ParameterError, match=r"^g\[0\]: expected a positive number, got -1"):
        finite_tuple("g", [-1], positive=True)
    with pytest.raises(ParameterError, match=r"^g: expected a finite number > 0 or a non-empty"):
        finite_tuple("g", [], positive=True)
