"""The tuner's robustness constraints on ``-v2`` ids (real sensing), for
:mod:`wipcart.calibration.tune`.

A candidate keeps a gain margin >= :data:`MIN_GAIN_MARGIN_DB` and a phase margin >=
:data:`MIN_PHASE_MARGIN_DEG` at the plant input of its sampled loop with the id's delay
(:func:`wipcart.baselines.margins.margins`), and under each harder sensing (the id's delay
plus :data:`EXTRA_DELAY_STEPS` periods; ``sensor_noise_scale`` = :data:`HARD_NOISE_SCALE`)
it does not fail, does not track worse (m) and raises no more safety events than
``lqr_dob_ff`` on the same episodes. ``run(settings, seeds)`` is the tuner's episode runner
(totals ``rms_m``, ``failures``, ``safety_events``); ``settings["sensing"]`` holds the env
keywords of a harder sensing.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from wipcart.baselines import margins
from wipcart.calibration.factory import controller as make_controller
from wipcart.envs.scenarios import version_of

MIN_GAIN_MARGIN_DB = 6.0
MIN_PHASE_MARGIN_DEG = 30.0
EXTRA_DELAY_STEPS = 2
HARD_NOISE_SCALE = 2.0


def setup(env_id: str, overrides: dict[str, float]) -> dict[str, Any] | None:
    """For a ``-v2`` id (real sensing): the id's delay, its env for the margins' controller,
    and the two harder sensings of :data:`CONSTRAINTS` by name; None for ``-v1``."""
    if version_of(env_id).number < 2:
        return None
    env = gym.make(env_id, params=overrides)
    delay = env.unwrapped.delay.steps
    return {
        "env": env,
        "delay_steps": delay,
        "sensings": {
            "2_extra_periods": {"action_delay_steps": delay + EXTRA_DELAY_STEPS},
            "2x_noise": {"sensor_noise_scale": HARD_NOISE_SCALE},
        },
    }


MARGIN_CONSTRAINTS = ("gain_margin_below_6_db", "phase_margin_below_30_deg")
# Under each harder sensing: no failure, and neither worse tracking (m) nor more safety
# events than lqr_dob_ff on the same episodes, so that a tuned row does not buy its
# tracking with a loop that collapses or floods the detector when sensing gets worse.
PER_SENSING = ("failures_at_{}", "rms_over_reference_at_{}_m", "extra_events_at_{}")
CONSTRAINTS = MARGIN_CONSTRAINTS + tuple(
    key.format(sensing) for sensing in ("2_extra_periods", "2x_noise") for key in PER_SENSING
)


def constraints_text(hard: dict[str, Any]) -> str:
    """These constraints in words, as the tuned entry records them."""
    return (
        f"gain margin >= {MIN_GAIN_MARGIN_DB:g} dB and phase margin >= "
        f"{MIN_PHASE_MARGIN_DEG:g} deg with {hard['delay_steps']} period(s) of delay; "
        f"with {EXTRA_DELAY_STEPS} extra periods of delay and at "
        f"sensor_noise_scale={HARD_NOISE_SCALE:g}: no failure, and RMS and safety events "
        "<= lqr_dob_ff's on the same episodes (search and validation)"
    )


def add_references(hard: dict[str, Any] | None, run: Any, seeds: dict[str, list[int]]) -> None:
    """Store in ``hard`` the episode seeds by set (``tuning``, ``validation``) and
    lqr_dob_ff's totals on each set under each harder sensing, which the trials are held to."""
    if hard is None:
        return
    hard["seeds"] = seeds
    hard["references"] = {
        on: {
            name: run({"name": "lqr_dob_ff", "sensing": sensing}, on_seeds)
            for name, sensing in hard["sensings"].items()
        }
        for on, on_seeds in seeds.items()
    }


def sensing_values(settings: dict[str, Any], run: Any, *, hard: dict[str, Any], on: str) -> dict:
    """The :data:`PER_SENSING` values of ``settings`` (feasible when <= 0) on the episode
    set ``on`` (``tuning`` or ``validation``), by constraint name."""
    out = {}
    for name, sensing in hard["sensings"].items():
        totals = run({**settings, "sensing": sensing}, hard["seeds"][on])
        reference = hard["references"][on][name]
        failures, rms, events = (key.format(name) for key in PER_SENSING)
        out[failures] = float(totals["failures"])
        out[rms] = totals["rms_m"] - reference["rms_m"]
        out[events] = float(totals["safety_events"] - reference["safety_events"])
    return out


def constraints(settings: dict[str, Any], run: Any, *, hard: dict[str, Any]) -> dict[str, float]:
    """The :data:`CONSTRAINTS` of a candidate's ``settings`` (feasible when <= 0), by name:
    its loop's margins with the id's delay, and its failures, tracking and safety events on
    the tuning episodes under each harder sensing."""
    name, options = settings["name"], {k: v for k, v in settings.items() if k != "name"}
    m = margins.margins(make_controller(name, hard["env"], **options), hard["delay_steps"])
    return {
        "gain_margin_db": m["gain_margin_db"],
        "phase_margin_deg": m["phase_margin_deg"],
        MARGIN_CONSTRAINTS[0]: MIN_GAIN_MARGIN_DB - m["gain_margin_db"],
        MARGIN_CONSTRAINTS[1]: MIN_PHASE_MARGIN_DEG - m["phase_margin_deg"],
        **sensing_values(settings, run, hard=hard, on="tuning"),
    }
