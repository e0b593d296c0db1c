"""Interval estimates for the report's "fraction of runs that ..." statements."""

from __future__ import annotations

from dataclasses import dataclass

from scipy import stats as _st

from fjr_mj.errors import ParameterError

__all__ = ["Proportion", "clopper_pearson"]


@dataclass(frozen=True)
class Proportion:
    """``k`` of ``n`` runs, with its exact (Clopper–Pearson) two-sided interval.

    Attributes:
        k: runs that have the property.
        n: runs in all (n ≥ 1).
        low, high: the interval's bounds on the true fraction, in [0, 1].
        confidence: the interval's coverage (0.95: 95 %).
    """

    k: int
    n: int
    low: float
    high: float
    confidence: float

    @property
    def fraction(self) -> float:
        return self.k / self.n

    def text(self) -> str:
        """``"8/8 (95 % CI 63–100 %)"``: the count and the interval in whole per cent."""
        pct = round(100 * self.confidence)
        return (
            f"{self.k}/{self.n} ({pct} % CI {100 * self.low:.0f}–{100 * self.high:.0f} %)"
        )

    def to_json(self) -> dict[str, float | int]:
        return {"k": self.k, "n": self.n, "low": self.low, "high": self.high,
                "confidence": self.confidence}


def clopper_pearson(k: int, n: int, *, confidence: float = 0.95) -> Proportion:
    """The exact binomial interval for a fraction observed as ``k`` of ``n``.

    Its bounds solve P(X ≥ k | n, low) = α/2 and P(X ≤ k | n, high) = α/2 with α = 1 −
    confidence (Clopper & Pearson 1934), written through the beta quantiles
    low = B⁻¹(α/2; k, n − k + 1), high = B⁻¹(1 − α/2; k + 1, n − k); low = 0 at k = 0 and
    high = 1 at k = n. So 0 failures in 8 bound the failure rate below 36.9 %, and in 200
    below 1.8 %.

    Raises:
        ParameterError: n < 1, k outside [0, n], or confidence outside (0, 1).
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ParameterError(f"clopper_pearson: n must be an integer >= 1, got {n!r}")
    if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= n:
        raise ParameterError(f"clopper_pearson: k must be an integer in [0, {n}], got {k!r}")
    if not 0.0 < confidence < 1.0:
        raise ParameterError(f"clopper_pearson: confidence must be in (0, 1), got {confidence!r}")
    a = 1.0 - confidence
    low = 0.0 if k == 0 else float(_st.beta.ppf(a / 2, k, n - k + 1))
    high = 1.0 if k == n else float(_st.beta.ppf(1 - a / 2, k + 1, n - k))
    return Proportion(k=k, n=n, low=low, high=high, confidence=confidence)
