"""The settings of ``wipcart tune`` (:func:`wipcart.calibration.tune.search`'s arguments) as
a pydantic model, checked before any episode: an env id and whole-number counts."""

from __future__ import annotations

from typing import Annotated

from pydantic import StrictStr

from wipcart.core.errors import UsageError
from wipcart.core.validation import Section, Wording, checked, explained, number, validate
from wipcart.envs.scenarios import check_env_id

Count = number(whole=True, ge=1)


class SearchSettings(Section):
    """What the search runs: its env, trials, train episodes per trial (and for the
    validation), the sampler's seed and the processes running episodes."""

    env_id: Annotated[explained(StrictStr, "an env id"), checked(check_env_id)]
    trials: Count
    episodes: Count
    seed: number(whole=True, ge=0)
    workers: Count
    validation_episodes: Count


def check_settings(**given: object) -> SearchSettings:
    """The :class:`SearchSettings` of ``given``; :class:`UsageError` naming the bad one, e.g.
    ``tune setting trials must be a whole number >= 1, got 0``."""
    wording = Wording(source="wipcart tune", noun="tune setting")
    return validate(SearchSettings, given, UsageError, wording)
