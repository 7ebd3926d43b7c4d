"""Writing result files so that an interrupt never leaves half of one, and JSON of numpy values."""

from __future__ import annotations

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
