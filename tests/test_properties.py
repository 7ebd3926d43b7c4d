"""Property-based tests: random parameters, options and actions within and just outside the
documented ranges. Documented input runs to its end (or falls, or flags a physics blow-up);
input just outside is refused with a ValueError that names what is wrong; nothing else is
raised; observations stay finite and inside the observation space.
``WIPCART_HYPOTHESIS_EXAMPLES=500 pytest tests/test_properties.py`` runs longer."""

from __future__ import annotations

import math
import os
import re

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import wipcart
from wipcart.envs.params import PARAM_SPECS, SPLIT_NAMES, TIMING_KEYS, drawn_keys

EXAMPLES = int(os.environ.get("WIPCART_HYPOTHESIS_EXAMPLES", "20"))
KEYS = sorted(set(PARAM_SPECS) - set(TIMING_KEYS))
# Keys whose admissible values depend on each other or on the scene's geometry (kinetic <=
# static friction; every wheel before the ramp): each of those refusals is provoked in
# test_env_errors.py. Every other key is free within its own interval.
COUPLED = {
    "wheel_radius_m",
    "grip_reach_m",
    "ramp_start_m",
    "ramp_slope_deg",
    "cart_static_friction_n",
    "cart_kinetic_friction_n",
}
FREE = sorted(set(KEYS) - COUPLED)
# What some split draws anew at every reset: pinned per episode, never a constructor override.
DRAWN = set().union(*(drawn_keys(split, PARAM_SPECS) for split in SPLIT_NAMES))
SLOW = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@st.composite
def inside(draw, key: str) -> float:
    """A value inside ``key``'s documented interval: 0.3-3x the default, the included lower
    end, or 1e4x the default (a robot no one would build, which must still run or flag)."""
    spec = PARAM_SPECS[key]
    edges = [spec.default * 1e4]
    if spec.low_inclusive:
        edges.append(spec.low)
    return draw(
        st.one_of(st.floats(0.3, 3.0).map(lambda f: spec.default * f), st.sampled_from(edges))
    )


def outside(key: str) -> list[float]:
    """Values just outside ``key``'s interval, or not numbers at all."""
    spec = PARAM_SPECS[key]
    bad = [math.nan, math.inf, -math.inf]
    if math.isfinite(spec.low):
        bad += [spec.low - 1.0, -abs(spec.default) - 1.0]
        if not spec.low_inclusive:
            bad.append(spec.low)
    if math.isfinite(spec.high):
        bad.append(spec.high)
    return bad


@st.composite
def free_sets(draw, max_size: int = 3, pinned: bool = False) -> dict[str, float]:
    free = FREE if pinned else sorted(set(FREE) - DRAWN)
    keys = draw(st.lists(st.sampled_from(free), max_size=max_size, unique=True))
    return {k: draw(inside(k)) for k in keys}


actions = st.lists(
    st.one_of(st.floats(-1.5, 1.5), st.sampled_from([-1.0, 1.0, 0.0])), min_size=1, max_size=30
)
# The step on which a NaN action comes, if any (some beyond the episode's end).
nan_steps = st.one_of(st.none(), st.integers(0, 2000))


@SLOW
@given(
    env_id=st.sampled_from(wipcart.ENV_IDS),
    params=free_sets(),
    pinned=free_sets(max_size=2, pinned=True),
    split=st.sampled_from(SPLIT_NAMES),
    seed=st.integers(0, 2**31 - 1),
    sequence=actions,
    nan_step=nan_steps,
)
def test_documented_input_runs_to_its_end(
    env_id, params, pinned, *, split, seed, sequence, nan_step
):
    # Never refused: a ValueError here fails the test.
    env = gym.make(env_id, params=params)
    obs, info = env.reset(seed=seed, options={"split": split, "params": pinned})
    space = env.observation_space
    assert np.all(np.isfinite(obs)) and space.contains(obs)
    for k in range(env.unwrapped.episode_steps + 1):
        action = np.array([sequence[k % len(sequence)]], dtype=np.float32)
        if k == nan_step:
            action[0] = math.nan
            with pytest.raises(ValueError, match="not finite"):
                env.step(action)
            event("NaN action refused")
            return
        obs, reward, terminated, truncated, info = env.step(action)
        assert np.all(np.isfinite(obs)) and space.contains(obs), obs
        assert math.isfinite(reward)
        assert info["physics_error"] == (not np.isfinite(info["tau_d"]).all())
        if info["physics_error"]:
            assert terminated
        if terminated or truncated:
            assert truncated == (k + 1 == env.unwrapped.episode_steps and not terminated)
            event("physics error" if info["physics_error"] else "ran to its end")
            return
    raise AssertionError("the episode ran past its registered length")


@st.composite
def one_bad_input(draw) -> tuple[dict, dict, str, str]:
    """Documented input with exactly one thing wrong, and the name the refusal must give."""
    params, pinned = draw(free_sets()), draw(free_sets(max_size=2, pinned=True))
    where = draw(st.sampled_from(["params", "pinned", "split"]))
    if where == "split":
        return params, pinned, draw(st.sampled_from(["validation", "Test", ""])), "split"
    key = draw(st.sampled_from(KEYS))
    (params if where == "params" else pinned)[key] = draw(st.sampled_from(outside(key)))
    return params, pinned, draw(st.sampled_from(SPLIT_NAMES)), key


@SLOW
@given(env_id=st.sampled_from(wipcart.ENV_IDS), bad=one_bad_input(), seed=st.integers(0, 99))
def test_input_just_outside_is_refused_naming_what_is_wrong(env_id, bad, seed):
    params, pinned, split, name = bad
    with pytest.raises(ValueError, match=re.escape(name)):
        env = gym.make(env_id, params=params)
        env.reset(seed=seed, options={"split": split, "params": pinned})


sensor_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e3, 1e3),
    st.sampled_from([math.pi, -math.pi, 600.0, 1e300]),
)


@settings(max_examples=10 * EXAMPLES, deadline=None)
@given(
    state=st.tuples(*[sensor_values] * 4),
    ref=st.tuples(*[sensor_values] * 3),
    r_w=st.sampled_from([0.1, 0.037, 1.0]),
)
def test_observation_is_the_float32_values_clipped_to_the_space(state, ref, r_w):
    """The bounds are checked in floats and clipped only when reached: the result is the
    clip of every value in float32, bit for bit (NaN stays NaN)."""
    env = gym.make("wipcart/PushCartRamp-v1").unwrapped
    sensors, high = env.sensors, env.observation_space.high
    psi, thw, dpsi, dthw = state
    x, v, a = ref
    values = (psi, thw, dpsi, dthw, x / r_w, v / r_w, a / r_w, x - r_w * thw, v - r_w * dthw)
    with np.errstate(invalid="ignore", over="ignore"):  # inf - inf, beyond float32
        obs = sensors.observe(None, state, ref, r_w, tuple(high.tolist()))
        expected = np.clip(np.array(values, dtype=np.float32), -high, high)
    assert obs.dtype == np.float32 and obs.tobytes() == expected.tobytes()
