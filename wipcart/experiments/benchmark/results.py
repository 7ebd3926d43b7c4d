"""The benchmark's result file ``episodes.csv``: episode seeds, columns, their types, and I/O.

One row per controller x env x episode: the identifying columns, the metrics of
:data:`wipcart.evaluation.metrics.METRIC_TYPES` in their order, then the
episode's parameters (``param_*``) and bump schedule (JSON). Floats are written
with ``repr`` so that a resumed file equals an uninterrupted one byte for byte.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np

from wipcart.core.files import write_text_atomic
from wipcart.envs.params import PARAM_SPECS
from wipcart.evaluation.metrics import METRIC_COLUMNS, METRIC_TYPES

ID_COLUMNS = ("controller", "env_id", "episode", "seed")
TEXT_COLUMNS = frozenset({"controller", "env_id", "bump_schedule"})
INT_COLUMNS = frozenset({"episode", "seed"} | {k for k, t in METRIC_TYPES.items() if t is int})


def _fmt(value: Any) -> str:
    # repr round-trips a float exactly, so a resumed file equals an uninterrupted one.
    if isinstance(value, (bool, np.bool_)):
        return str(int(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def write_csv(path: Path, rows: list[dict[str, Any]], order: list[str]) -> None:
    rank = {name: i for i, name in enumerate(order)}
    # Rows of controllers not in this run stay in the file, after this run's ones.
    rows = sorted(
        rows,
        key=lambda r: (
            r["env_id"],
            rank.get(r["controller"], len(rank)),
            r["controller"],
            int(r["episode"]),
        ),
    )
    columns = [*ID_COLUMNS, *METRIC_COLUMNS]
    extra = sorted({k for r in rows for k in r} - set(columns))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns + extra)
    for r in rows:
        w.writerow([_fmt(r.get(k, "")) for k in columns + extra])
    write_text_atomic(path, buf.getvalue())


def read_csv(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            if k in TEXT_COLUMNS:
                continue
            if v == "" and k.startswith("param_"):
                # A parameter added after the row was written had its default then.
                v = PARAM_SPECS[k.removeprefix("param_")].default
            r[k] = int(v) if k in INT_COLUMNS else float(v)
    return rows
