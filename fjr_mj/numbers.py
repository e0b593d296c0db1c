"""One check for the numbers fjr_mj accepts from users, by the schema library (pydantic).

A number is a Python int or float (bools and strings refused, as the scenario schema does),
finite, and inside optional bounds. :func:`finite` raises :class:`~fjr_mj.errors.ParameterError`
naming the setting; :func:`is_finite` only tells.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import Field, StrictFloat, StrictInt, TypeAdapter, ValidationError

from fjr_mj.errors import ParameterError

__all__ = ["finite", "is_finite"]

_NUMBER = TypeAdapter(Annotated[StrictInt | StrictFloat, Field(allow_inf_nan=False)])


def is_finite(value: Any) -> bool:
    """Whether ``value`` is a finite int or float (not a bool)."""
    try:
        _NUMBER.validate_python(value)
    except ValidationError:
        return False
    return True


def finite(
    name: str, value: Any, *, positive: bool = False, nonneg: bool = False, what: str = "number"
) -> float:
    """``value`` as a float, or ParameterError ``"{name}: expected a finite {what}, got ..."``.

    Args:
        name: the setting, as the user wrote it (``timestep_s``, ``link[2].mass``).
        positive, nonneg: also require > 0 or ≥ 0.
        what: the noun of the message (``number``, ``number of seconds``...).
    """
    if not is_finite(value):
        raise ParameterError(f"{name}: expected a finite {what}, got {value!r}")
    if positive and not value > 0:
        raise ParameterError(f"{name}: expected a positive {what}, got {value!r}")
    if nonneg and not value >= 0:
        raise ParameterError(f"{name}: expected a {what} >= 0, got {value!r}")
    return float(value)
