"""The checks every layer shares: a name among valid ones, and ``KEY=VALUE`` pairs."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, TypeVar

from wipcart.core.errors import UsageError

T = TypeVar("T")


def check_choice(
    value: T, valid: Iterable[T], what: str, error: type[Exception] = ValueError, hint: str = ""
) -> T:
    """Return ``value`` if it is one of ``valid``; else raise ``error`` naming the valid ones.

    The message reads ``unknown <what> <value>; valid ones are [...]`` followed by
    ``hint`` (how to fix it), the form every "unknown X" error of wipcart takes.
    """
    options = list(valid)
    if value not in options:
        raise error(f"unknown {what} {value!r}; valid ones are {options}{hint}")
    return value


def parse_assignments(pairs: Sequence[str] | None, option: str) -> dict[str, str]:
    """``{"key": "value"}`` from ``["key=value", ...]``; :class:`UsageError` naming ``option``
    if an item has no ``=``. Values stay text: each caller converts them (float, YAML)."""
    out: dict[str, Any] = {}
    for pair in pairs or ():
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise UsageError(f"{option} takes KEY=VALUE, got {pair!r}")
        out[key] = value
    return out
