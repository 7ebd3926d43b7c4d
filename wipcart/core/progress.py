"""One progress bar for every long job (training, benchmark, robustness grid, reproduction,
sweep, tuning): tqdm's, on stderr; silent when disabled or when tqdm (part of the ``train``
extra) is not installed."""

from __future__ import annotations

from typing import Any


class _Silent:
    n = 0
    total = 0

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_postfix_str(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> _Silent:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def progress_bar(
    total: int,
    *,
    unit: str,
    desc: str,
    enabled: bool = True,
    initial: int = 0,
    scale: bool = False,
) -> Any:
    """A tqdm bar of ``total`` ``unit`` named ``desc`` (``initial`` of them done already),
    closed by ``close()`` or at the end of a ``with`` block; ``scale`` writes its counts with
    SI prefixes (``45.7k``), for counts in the thousands such as env steps."""
    try:
        from tqdm import tqdm
    except ImportError:
        enabled = False
    if not enabled:
        bar = _Silent()
        bar.n, bar.total = initial, total
        return bar
    return tqdm(total=total, initial=initial, unit=unit, desc=desc, unit_scale=scale)
