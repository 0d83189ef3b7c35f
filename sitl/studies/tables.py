"""The one CSV writer of the studies: rows of dicts, one column per key."""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any


def cell(v: Any) -> str:
    """A value as a CSV cell: floats to 6 significant digits, NaN and None empty."""
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return "" if v is None else str(v)


def write_csv(rows: Iterable[dict], path: Path | str, columns: Sequence[str] | None = None) -> Path:
    """Write ``rows`` to ``path`` (its folder created); ``columns`` default to every key in the
    order first seen, a row without a key leaving its cell empty."""
    rows = list(rows)
    if columns is None:
        seen: dict[str, None] = {}
        for r in rows:
            seen.update(dict.fromkeys(r))
        columns = list(seen)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow([cell(r.get(c)) for c in columns])
    return path
