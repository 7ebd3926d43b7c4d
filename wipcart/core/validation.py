"""Config files as pydantic models: the field types wipcart's configs share, and one
translation of pydantic's errors into wipcart's one-line messages.

A config (a training YAML, a sweep's grid, the tuner's settings) is a :class:`Section`:
unknown keys are refused (``extra="forbid"``) and named with the valid ones. Each field type
here carries the rule it checks, so that :func:`validate` can say what is valid without
reading pydantic's own words: ``<noun> <key path> must be <rule>, got <value>``, ``unknown
<noun> <key path> <value>; valid ones are [...]``, ``<file> lacks [...]``. A check of wipcart's
own (an env id, a residual's preview) runs as a validator (:func:`checked`) and keeps its
message.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Annotated, Any, Literal, TypeVar

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    WrapValidator,
    model_validator,
)
from pydantic_core import ErrorDetails, PydanticCustomError

M = TypeVar("M", bound=BaseModel)

RULE = "rule"  # the error types of this module's field types, read by validate()
CHOICE = "choice"
UNKNOWN = "unknown_keys"


def _refusing(kind: Any, error_type: str, template: str, context: dict[str, Any]) -> Any:
    """``kind`` whose own refusals become one error ``error_type`` with ``context``; those of
    its items (a list's entries, a mapping's fields) stay theirs, each naming itself."""

    def refuse(value: Any, handler: Callable[[Any], Any]) -> Any:
        try:
            return handler(value)
        except ValidationError as err:
            if any(e["loc"] for e in err.errors()):
                raise
            raise PydanticCustomError(error_type, template, context) from None

    return Annotated[kind, WrapValidator(refuse)]


def explained(kind: Any, rule: str) -> Any:
    """``kind`` refused as ``must be <rule>``, e.g. ``explained(StrictBool, "true or false")``."""
    return _refusing(kind, RULE, "must be {rule}", {"rule": rule})


def choice(options: Iterable[str]) -> Any:
    """One of ``options``, refused as ``unknown ...; valid ones are [...]`` (as
    :func:`wipcart.core.checks.check_choice` words it)."""
    valid = list(options)
    return _refusing(
        Literal[tuple(valid)], CHOICE, "unknown; valid ones are {valid}", {"valid": valid}
    )


def checked(check: Callable[[Any], Any]) -> AfterValidator:
    """A check of wipcart's own as a validator: ``check(value)`` raises ValueError with the
    message to show; the value stays as written."""

    def validator(value: Any) -> Any:
        check(value)
        return value

    return AfterValidator(validator)


def number_from_text(value: Any) -> Any:
    """``float(value)`` for text that reads as a number, else ``value``: YAML 1.1 reads ``1e-4``
    (no dot) as text, and a user writing it means a number."""
    try:
        return float(value) if isinstance(value, str) else value
    except ValueError:
        return value


def _count_from_float(value: Any) -> Any:
    """``1e3`` or ``1000.0`` for a count is that count (SB3 takes it)."""
    value = number_from_text(value)
    return int(value) if isinstance(value, float) and value.is_integer() else value


def _int_as_written(value: Any, handler: Callable[[Any], Any]) -> Any:
    """A float field keeps an int as an int (``10``, not ``10.0``, in the resolved config)."""
    checked_value = handler(value)
    return value if type(value) is int else checked_value


def number(
    *,
    whole: bool = False,
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
) -> Any:
    """A finite number (a whole one if ``whole``) ``> gt``, ``>= ge`` and ``<= le`` (those
    given); a bool is no number. Text that reads as a number is that number
    (:func:`number_from_text`), and for a whole number a whole float is an int."""
    bounds = {k: v for k, v in (("gt", gt), ("ge", ge), ("le", le)) if v is not None}
    if whole:
        kind = Annotated[int, Strict(), Field(**bounds), BeforeValidator(_count_from_float)]
    else:
        kind = Annotated[
            float,
            Strict(),
            Field(allow_inf_nan=False, **bounds),
            WrapValidator(_int_as_written),
            BeforeValidator(number_from_text),
        ]
    signs = {"gt": ">", "ge": ">=", "le": "<="}
    limits = " and ".join(f"{signs[k]} {v:g}" for k, v in bounds.items())
    return explained(kind, " ".join(["a whole number" if whole else "a number", limits]).strip())


class Section(BaseModel):
    """A mapping of known keys: a key it does not declare is refused, named with the valid ones
    (a subclass with ``extra="allow"`` passes such keys on unchecked)."""

    model_config = ConfigDict(extra="forbid")

    @model_validator(mode="wrap")
    @classmethod
    def _known_keys(cls, data: Any, handler: Callable[[Any], Any]) -> Any:
        if not isinstance(data, dict):
            open_keys = cls.model_config.get("extra") == "allow"
            rule = "a mapping" if open_keys else f"a mapping with keys {sorted(cls.model_fields)}"
            raise PydanticCustomError(RULE, "must be {rule}", {"rule": rule})
        try:
            return handler(data)
        except ValidationError as err:
            unknown = [e["loc"][0] for e in err.errors() if e["type"] == "extra_forbidden"]
            if not unknown:
                raise
            keys = sorted(str(key) for key in unknown)
            context = {"keys": keys, "valid": sorted(cls.model_fields)}
            raise PydanticCustomError(UNKNOWN, "unknown key(s) {keys}", context) from None


@dataclass(frozen=True)
class Wording:
    """How one config's refusals read.

    Attributes
    ----------
    source : str
        Where the values come from, as the user named it (a file, a command).
    noun : str
        Names a key: ``<noun> <key path>``, e.g. ``config hyperparams.gamma``.
    prefix : str
        Put before the message of a check of wipcart's own (e.g. ``"config "``).
    unknown_hint, missing_hint : str
        How to fix unknown and missing keys, after the message; ``{key}`` in ``unknown_hint``
        is the first unknown key.
    """

    source: str
    noun: str
    prefix: str = ""
    unknown_hint: str = ""
    missing_hint: str = ""


def validate(model: type[M], data: Any, error: type[Exception], wording: Wording) -> M:
    """``model`` of ``data``; else ``error`` with the first problem in one line: unknown keys,
    else missing ones, else the first value refused (by its key path, e.g. ``methods[1].base``,
    with what was given and what is valid)."""
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise error(message(err.errors(include_url=False), wording)) from None


def message(errors: list[ErrorDetails], wording: Wording) -> str:
    """The line :func:`validate` raises for pydantic's ``errors`` of one config."""
    first = next(
        (e for kind in (UNKNOWN, "missing") for e in errors if e["type"] == kind), errors[0]
    )
    loc, context = first["loc"], first.get("ctx", {})
    if first["type"] == UNKNOWN:
        keys = context["keys"]
        hint = wording.unknown_hint.format(key=keys[0])
        return (
            f"unknown {wording.noun} key(s) {keys} in {_place(loc, wording)}; valid ones are "
            f"{context['valid']}{hint}"
        )
    if first["type"] == "missing":
        parent = loc[:-1]
        keys = [e["loc"][-1] for e in errors if e["type"] == "missing" and e["loc"][:-1] == parent]
        return f"{_place(parent, wording)} lacks {keys}{wording.missing_hint}"
    if first["type"] == "value_error":  # a check of wipcart's own: its message says it all
        return f"{wording.prefix}{context['error']}"
    name = f"{wording.noun} {key_path(loc)}" if loc else wording.source
    given = first["input"]
    if first["type"] == CHOICE:
        return f"unknown {name} {given!r}; valid ones are {context['valid']}"
    if first["type"] == RULE:
        return f"{name} must be {context['rule']}, got {given!r}"
    return f"{name}: {first['msg']}, got {given!r}"  # a type of pydantic's own


def key_path(loc: tuple[int | str, ...]) -> str:
    """``("methods", 1, "base")`` -> ``methods[1].base``."""
    text = ""
    for part in loc:
        text += f"[{part}]" if isinstance(part, int) else f".{part}" if text else str(part)
    return text


def _place(loc: tuple[int | str, ...], wording: Wording) -> str:
    """The section at ``loc``: the source itself, or ``methods[0] of <source>``."""
    return f"{key_path(loc)} of {wording.source}" if loc else wording.source
