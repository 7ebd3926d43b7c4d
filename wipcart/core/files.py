"""Writing result files so that an interrupt never leaves half of one, JSON of numpy values,
and reading back what the commands wrote."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def write_atomic(path: Path, writer: Callable[[Path], Any]) -> None:
    """Call ``writer(tmp)`` on a temporary name beside ``path``, then rename it onto ``path``.

    The temporary name keeps ``path``'s suffix, so writers that add one (SB3's
    ``save`` adds ``.zip``) write exactly the file that is renamed.
    """
    path = Path(path)
    tmp = path.with_name(f"{path.stem}.tmp{path.suffix}")
    writer(tmp)
    os.replace(tmp, path)


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    write_atomic(path, lambda p: Path(p).write_text(text))


def json_default(value: Any) -> Any:
    """``json.dumps(..., default=json_default)``: numpy scalars and arrays as Python values."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value)}")


def json_text(value: Any) -> str:
    """Strict JSON (indented) of ``value``: numpy values as Python ones, NaN and inf as
    ``null`` (strict parsers reject ``NaN``)."""
    return json.dumps(_finite(value), indent=2, default=json_default, allow_nan=False)


def _finite(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    return value


# The file that marks each kind of output folder, and what it is.
RUN_MARKERS = {
    "benchmark.json": "a benchmark",
    "manifest.json": "a training run",
    "sweep.json": "a sweep",
}


def check_out_kind(out: Path, marker: str, error: type[Exception]) -> None:
    """Refuse (``error``) an ``--out`` that holds another kind of run than ``marker``'s."""
    for name, kind in RUN_MARKERS.items():
        if name != marker and (out / name).exists():
            raise error(f"{out} holds {name} ({kind}); choose another --out")


def read_json_object(path: Path) -> dict[str, Any]:
    """The JSON object in ``path``; ValueError if it is not JSON (or not text) or holds
    another value."""
    value = json.loads(Path(path).read_text())
    if not isinstance(value, dict):
        raise ValueError(f"{Path(path).name} holds {type(value).__name__}, not a JSON object")
    return value
