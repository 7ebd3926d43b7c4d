"""One progress bar for every long job (benchmark, training, tuning): tqdm's, on stderr;
silent when disabled or when tqdm (part of the ``train`` extra) is not installed."""

from __future__ import annotations

from typing import Any


class _Silent:
    n = 0
    total = 0

    def update(self, n: int = 1) -> None:
        self.n += n

    def close(self) -> None:
        pass


def progress_bar(
    total: int, *, unit: str, desc: str, enabled: bool = True, initial: int = 0
) -> Any:
    """A tqdm bar of ``total`` ``unit`` named ``desc`` (``initial`` of them done already)."""
    try:
        from tqdm import tqdm
    except ImportError:
        enabled = False
    if not enabled:
        bar = _Silent()
        bar.n, bar.total = initial, total
        return bar
    return tqdm(total=total, initial=initial, unit=unit, desc=desc, unit_scale=True)
