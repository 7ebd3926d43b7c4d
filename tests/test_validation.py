"""The field types of the config models and how their refusals read
(wipcart.core.validation): numbers as YAML writes them, key paths, unknown and missing keys."""

from __future__ import annotations

import math

import pytest
from pydantic import StrictBool

from wipcart.core.errors import UsageError
from wipcart.core.validation import Section, Wording, choice, explained, key_path, number, validate

WORDING = Wording(source="grid.yaml", noun="grid", prefix="grid ", missing_hint="; see the docs")


class Leaf(Section):
    count: number(whole=True, ge=1)
    rate: number(gt=0, le=1) | None = None
    kind: choice(["a", "b"]) = None
    flag: explained(StrictBool, "true or false") = None


class Tree(Section):
    leaves: list[Leaf]


def _refusal(data: object) -> str:
    with pytest.raises(UsageError) as info:
        validate(Tree, data, UsageError, WORDING)
    return str(info.value)


@pytest.mark.parametrize(
    ("given", "read"),
    [(1, 1), (0.5, 0.5), ("5e-1", 0.5), ("1", 1.0)],
)
def test_a_number_is_kept_as_written_and_text_is_read_as_one(given, read):
    # YAML 1.1 reads 5e-1 (no dot) as text; an int written for a float setting stays an int.
    leaf = validate(Leaf, {"count": 1, "rate": given}, UsageError, WORDING)
    assert leaf.rate == read and type(leaf.rate) is type(read)


def test_a_whole_float_is_a_count_and_a_fraction_is_not():
    leaf = validate(Leaf, {"count": 8.0}, UsageError, WORDING)
    assert leaf.count == 8 and type(leaf.count) is int
    assert _refusal({"leaves": [{"count": 1.5}]}).endswith("got 1.5")


@pytest.mark.parametrize("given", [True, math.nan, math.inf, 0, 2, "abc"])
def test_a_bool_a_non_finite_number_or_one_out_of_range_is_refused_with_the_range(given):
    message = _refusal({"leaves": [{"count": 1}, {"count": 1, "rate": given}]})
    assert message == f"grid leaves[1].rate must be a number > 0 and <= 1, got {given!r}"


def test_a_choice_lists_the_valid_ones_and_a_flag_says_true_or_false():
    assert _refusal({"leaves": [{"count": 1, "kind": "c"}]}) == (
        "unknown grid leaves[0].kind 'c'; valid ones are ['a', 'b']"
    )
    assert _refusal({"leaves": [{"count": 1, "flag": 1}]}) == (
        "grid leaves[0].flag must be true or false, got 1"
    )


def test_unknown_keys_come_first_all_of_them_with_the_valid_ones():
    message = _refusal({"leaves": [{"count": 0, "size": 1, "colour": 2}]})
    assert message == (
        "unknown grid key(s) ['colour', 'size'] in leaves[0] of grid.yaml; valid ones are "
        "['count', 'flag', 'kind', 'rate']"
    )


def test_missing_keys_are_named_together_with_the_fix():
    assert _refusal({}) == "grid.yaml lacks ['leaves']; see the docs"
    assert _refusal({"leaves": [{}]}) == "leaves[0] of grid.yaml lacks ['count']; see the docs"


def test_a_section_that_is_not_a_mapping_lists_its_keys():
    assert _refusal([1]) == "grid.yaml must be a mapping with keys ['leaves'], got [1]"


def test_a_key_path_indexes_lists_and_dots_mappings():
    assert key_path(("methods", 1, "base")) == "methods[1].base"
    assert key_path(("seeds", 0)) == "seeds[0]"
    assert key_path(()) == ""
