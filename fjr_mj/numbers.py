"""One check for the numbers fjr_mj accepts from users, by the schema library (pydantic).

A number is a Python int or float (bools and strings refused, as the scenario schema does),
finite, and inside optional bounds. :func:`finite` raises :class:`~fjr_mj.errors.ParameterError`
naming the setting; :func:`finite_tuple` does the same for "a number or a list of numbers";
:func:`is_finite` only tells.
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from pydantic import Field, StrictFloat, StrictInt, TypeAdapter, ValidationError

from fjr_mj.errors import ParameterError

__all__ = ["finite", "finite_tuple", "is_finite"]

_NUMBER = TypeAdapter(Annotated[StrictInt | StrictFloat, Field(allow_inf_nan=False)])


def is_finite(value: Any) -> bool:
    """Whether ``value`` is a finite int or float (not a bool)."""
    try:
        _NUMBER.validate_python(value)
    except ValidationError:
        return False
    return True


def _range(positive: bool, nonneg: bool, below: float | None, at_most: float | None) -> str:
    """The bounds as the message's suffix: "", " > 0", " >= 0", " < 1", " <= 1", " in [0, 1)"..."""
    if below is not None and at_most is not None:
        raise TypeError("finite: give at most one of below= and at_most=")
    if below is None and at_most is None:
        return " > 0" if positive else " >= 0" if nonneg else ""
    high, close = (below, ")") if below is not None else (at_most, "]")
    if positive or nonneg:
        return f" in {'(' if positive else '['}0, {high:g}{close}"
    return f" {'<' if close == ')' else '<='} {high:g}"


def finite(
    name: str,
    value: Any,
    *,
    positive: bool = False,
    nonneg: bool = False,
    below: float | None = None,
    at_most: float | None = None,
    what: str = "number",
) -> float:
    """``value`` as a float, or ParameterError ``"{name}: expected a finite {what}, got ..."``.

    Args:
        name: the setting, as the user wrote it (``timestep_s``, ``link[2].mass``).
        positive, nonneg: also require > 0 or ≥ 0.
        below, at_most: also require < ``below`` or ≤ ``at_most`` (one of them at most).
        what: the noun of the message (``number``, ``number of seconds``...).

    With bounds, the message states them: ``"fl.singular_margin: expected a number in [0, 1),
    got 1.5"``; a value that is no finite number at all gets ``"expected a finite number in
    [0, 1), got nan"``.
    """
    bounds = _range(positive, nonneg, below, at_most)
    if not is_finite(value):
        raise ParameterError(f"{name}: expected a finite {what}{bounds}, got {value!r}")
    ok = (
        (not positive or value > 0)
        and (not nonneg or value >= 0)
        and (below is None or value < below)
        and (at_most is None or value <= at_most)
    )
    if not ok:
        if bounds == " > 0":  # "a positive number", as every message has said
            raise ParameterError(f"{name}: expected a positive {what}, got {value!r}")
        raise ParameterError(f"{name}: expected a {what}{bounds}, got {value!r}")
    return float(value)


def finite_tuple(
    name: str, value: Any, *, positive: bool = False, nonneg: bool = False, what: str = "number"
) -> tuple[float, ...]:
    """A number or a non-empty list of numbers as a tuple of floats, each checked by :func:`finite`.

    A list's entries are named ``{name}[i]`` in the message (0-based, as in the scenario
    schema); anything else (a string, a mapping, an empty list) is a ParameterError
    ``"{name}: expected a finite number or a non-empty list of them, got ..."``. Numpy arrays
    count as lists.
    """
    kw: dict[str, Any] = {"positive": positive, "nonneg": nonneg, "what": what}
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)) and value:
        return tuple(finite(f"{name}[{i}]", v, **kw) for i, v in enumerate(value))
    if isinstance(value, (list, tuple)) or not is_finite(value):
        bounds = _range(positive, nonneg, None, None)
        raise ParameterError(
            f"{name}: expected a finite {what}{bounds} or a non-empty list of them, got {value!r}"
        )
    return (finite(name, value, **kw),)
