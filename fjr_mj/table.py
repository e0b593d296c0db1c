"""The table ``fjr-mj run`` prints: one row per run (:func:`fjr_mj.sweep.format_table`) up to
:data:`ROWS_UP_TO` runs, above that an aggregate (:func:`format_aggregate`): the count of each
status and of settled runs, and per metric the median, the 5 % and 95 % percentiles and the
worst value over the completed runs."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["ROWS_UP_TO", "TABLE_MODES", "format_aggregate", "format_runs"]

#: Runs up to which ``--table auto`` prints one row per run; above it, the aggregate.
ROWS_UP_TO = 20
#: ``--table`` choices: ``auto`` (rows up to ROWS_UP_TO runs, else the aggregate), ``full``
#: or ``rows`` (every row), ``aggregate``.
TABLE_MODES = ("auto", "full", "rows", "aggregate")
#: Percentiles shown (linear interpolation between order statistics, numpy's default).
PERCENTILES = (5.0, 95.0)


def format_runs(outcomes: Sequence[Any], mode: str = "auto") -> str:
    """The table for ``--table mode`` (one of :data:`TABLE_MODES`)."""
    from fjr_mj.sweep import format_table

    if mode not in TABLE_MODES:
        raise ValueError(f"--table: expected one of {', '.join(TABLE_MODES)}, got {mode!r}")
    if mode in ("full", "rows") or (mode == "auto" and len(outcomes) <= ROWS_UP_TO):
        return format_table(outcomes)
    return format_aggregate(outcomes)


def _counts(outcomes: Sequence[Any]) -> str:
    from fjr_mj.sweep import COMPLETED, DIVERGED, FAILED, NOT_RUN

    statuses = [o.status for o in outcomes]
    parts = [f"{statuses.count(s)} {s}" for s in (COMPLETED, DIVERGED, FAILED, NOT_RUN)]
    settled = sum(1 for o in outcomes if (o.metrics or {}).get("settled") is True)
    return f"{len(outcomes)} runs: {', '.join(parts)}; {settled} settled"


def format_aggregate(outcomes: Sequence[Any]) -> str:
    """The counts line, then one row per metric of :data:`fjr_mj.sweep.TABLE_COLUMNS`: how many
    completed runs define it (``n``), their median, 5 % and 95 % percentiles, and the worst (the
    largest: every column is an error, a time, an effort or a deflection, >= 0); ``-`` where no
    completed run defines it. Diverged runs are counted, not averaged in (their metrics are
    undefined or unbounded)."""
    from fjr_mj.sweep import COMPLETED, TABLE_COLUMNS

    done = [o.metrics or {} for o in outcomes if o.status == COMPLETED]
    header = ["metric", "n", "median", "p5", "p95", "worst"]
    rows = [header]
    for name, key, fmt in TABLE_COLUMNS:
        values = [m.get(key) for m in done]
        xs = np.array([v for v in values if isinstance(v, int | float) and not isinstance(v, bool)])
        if key == "settled" or xs.size == 0:
            if key != "settled":
                rows.append([name, "0", "-", "-", "-", "-"])
            continue
        stats = [np.median(xs), *np.percentile(xs, PERCENTILES), np.max(xs)]
        rows.append([name, str(xs.size)] + [fmt.format(float(v)) for v in stats])
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = [
        "  ".join(
            [r[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(r[1:], widths[1:], strict=True)]
        )
        for r in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    title = f"{_counts(outcomes)}; metrics over the {len(done)} completed run(s):"
    return "\n".join([title, *lines])
