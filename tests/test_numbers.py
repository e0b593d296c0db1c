"""The one number check (fjr_mj.numbers) behind parameters, timing and impacts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fjr_mj.errors import ParameterError
from fjr_mj.numbers import finite, is_finite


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
