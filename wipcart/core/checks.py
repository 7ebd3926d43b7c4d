"""The checks every layer shares: a name among valid ones, counts, ``KEY=VALUE`` pairs, and a
residual's preview look-aheads (its training config and its saved manifest)."""

from __future__ import annotations

import argparse
import functools
import math
import numbers
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, TypeVar

import numpy as np

from wipcart.core.errors import UsageError

T = TypeVar("T")


def is_bool(value: object) -> bool:
    """Whether ``value`` is a bool, which Python's number checks take for 0 or 1: the checks
    of numeric settings refuse it by type."""
    return isinstance(value, (bool, np.bool_))


def is_number(value: object) -> bool:
    """Whether ``value`` is a real number and not a bool (nor a string, which ``float`` would
    read)."""
    return isinstance(value, numbers.Real) and not is_bool(value)


def check_non_negative(name: str, value: float) -> None:
    """Refuse a setting ``name`` that is not a finite number >= 0 (a bool is no number)."""
    if not is_number(value) or not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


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
    if an item has no ``=``. A key given twice takes its last value, as a repeated option
    does in argparse (so a wrapper can append overrides to defaults). Values stay text:
    each caller converts them (float, YAML)."""
    out: dict[str, Any] = {}
    for pair in pairs or ():
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise UsageError(f"{option} takes KEY=VALUE, got {pair!r}")
        out[key] = value
    return out


@functools.cache
def _command_line_loader() -> type:
    """PyYAML's safe loader, reading ``1e-3`` as a number: YAML 1.1 takes a float without a
    dot for text, which no one means on a command line."""
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    exponent = re.compile(r"^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+$")
    Loader.add_implicit_resolver("tag:yaml.org,2002:float", exponent, list("-+.0123456789"))
    return Loader


def one_line(err: Exception) -> str:
    """``err`` in one line: PyYAML's message spans several, with the text and a caret."""
    mark = getattr(err, "problem_mark", None)
    if getattr(err, "problem", None) and mark is not None:
        return f"{err.problem} (line {mark.line + 1}, column {mark.column + 1})"
    return " ".join(str(err).split())


def yaml_value(text: str, label: str, error: type[UsageError] = UsageError) -> Any:
    """The YAML value of ``text`` (from the command line; ``1e-3`` is a number); ``error``
    naming ``label`` if it is not YAML, or if a mapping reads ``{key:value}``, which YAML
    takes for one key without a value (a space must follow the colon)."""
    import yaml

    try:
        value = yaml.load(text, Loader=_command_line_loader())  # a SafeLoader: no objects
    except yaml.YAMLError as err:
        raise error(f"{label}: {text!r} is not a YAML value ({one_line(err)})") from None
    if isinstance(value, dict):
        for key, item in value.items():
            if item is None and isinstance(key, str) and ":" in key:
                name, _, rest = key.partition(":")
                raise error(
                    f"{label}: {text!r} reads as the key {key!r} with no value; YAML needs a "
                    f"space after the colon: {{{name}: {rest}}}"
                )
    return value


def parse_yaml_values(pairs: Sequence[str] | None, option: str) -> dict[str, Any]:
    """``KEY=VALUE`` pairs with YAML values (:func:`yaml_value`)."""
    return {
        key: yaml_value(value, f"{option} {key}")
        for key, value in parse_assignments(pairs, option).items()
    }


def parse_float_values(pairs: Sequence[str] | None, option: str) -> dict[str, float]:
    """``KEY=VALUE`` pairs with numbers; :class:`UsageError` naming ``option`` for a non-number."""
    out: dict[str, float] = {}
    for key, value in parse_assignments(pairs, option).items():
        try:
            out[key] = float(value)
        except ValueError:
            raise UsageError(f"{option} {key} needs a number, got {value!r}") from None
    return out


def _whole_number(text: str, least: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < least:
        raise argparse.ArgumentTypeError(f"must be >= {least}, got {value}")
    return value


def seed_number(text: str) -> int:
    """An argparse type: a seed, a whole number >= 0 (NumPy's ``SeedSequence`` takes no other)."""
    return _whole_number(text, 0)


def positive_number(text: str) -> int:
    """An argparse type: a whole number >= 1 (a count or a size in pixels)."""
    return _whole_number(text, 1)


def preview_horizons(values: Any) -> tuple[float, ...]:
    """The look-aheads (s) of a residual's ``preview_s``: a non-empty list of numbers > 0;
    ValueError otherwise."""
    ok = (
        isinstance(values, (list, tuple))
        and values
        and all(
            isinstance(t, (int, float)) and not is_bool(t) and math.isfinite(t) and t > 0
            for t in values
        )
    )
    if not ok:
        raise ValueError(
            "preview_s must be a non-empty list of look-aheads > 0 in seconds (e.g. [0.25, 0.5];"
            f" leave it out for none), got {values!r}"
        )
    return tuple(float(t) for t in values)


def fade_fraction(value: Any) -> float | None:
    """A residual's ``fade_above``: None (no fade) or a fraction of the torque limit in
    [0, 1); ValueError otherwise."""
    if value is None:
        return None
    if is_bool(value) or not isinstance(value, (int, float)) or not 0 <= value < 1:
        raise ValueError(
            "fade_above must be a fraction of the torque limit in [0, 1), or null for no fade,"
            f" got {value!r}"
        )
    return float(value)


def refuse_unknown_kwargs(
    owner: str, unknown: Mapping[str, Any], valid: Iterable[str], *, hint: str = ""
) -> None:
    """TypeError naming the first of the ``unknown`` keyword arguments ``owner`` was given,
    the valid ones, and ``hint`` (where what was meant goes instead)."""
    if unknown:
        # Worded as Python's own TypeError: wrappers such as TorchRL's GymEnv match
        # "unexpected keyword argument 'frameskip'" to drop kwargs the env lacks.
        first, *rest = sorted(unknown)
        also = f" (also {rest})" if rest else ""
        raise TypeError(
            f"{owner} got an unexpected keyword argument {first!r}{also}; "
            f"valid ones are {sorted(valid)}.{' ' + hint if hint else ''}"
        )


def env_error_text(err: Exception) -> str:
    """``err``'s own message, without the sentence Gymnasium's ``make`` appends when it
    re-raises an env constructor's TypeError ("... was raised from the environment
    creator for ID with kwargs (...)")."""
    return str(err).split(" was raised from the environment creator for ")[0]
