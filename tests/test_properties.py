"""Property-based tests: random parameters, options and actions within and just outside the
documented ranges. Every episode runs to its end or is refused with a ValueError; nothing
else is raised; observations stay finite and inside the observation space; a blow-up is
flagged. ``WIPCART_HYPOTHESIS_EXAMPLES=500 pytest tests/test_properties.py`` runs longer."""

from __future__ import annotations

import math
import os

import gymnasium as gym
import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import wipcart
from wipcart.envs.params import PARAM_SPECS, SPLIT_NAMES, TIMING_KEYS

EXAMPLES = int(os.environ.get("WIPCART_HYPOTHESIS_EXAMPLES", "20"))
KEYS = sorted(set(PARAM_SPECS) - set(TIMING_KEYS))


@st.composite
def values(draw, key: str) -> float:
    spec = PARAM_SPECS[key]
    inside = spec.default * draw(st.floats(0.3, 3.0)) if spec.default else draw(st.floats(0, 1))
    edges = [spec.low, spec.low - 1.0, -abs(spec.default), 1e4 * spec.default, math.nan, math.inf]
    if math.isfinite(spec.high):
        edges.append(spec.high)
    return draw(st.one_of(st.just(inside), st.sampled_from(edges)))


@st.composite
def param_sets(draw, max_size: int = 3) -> dict[str, float]:
    keys = draw(st.lists(st.sampled_from(KEYS), max_size=max_size, unique=True))
    return {k: draw(values(k)) for k in keys}


actions = st.lists(
    st.one_of(st.floats(-1.5, 1.5), st.sampled_from([math.nan, -1.0, 1.0, 0.0])),
    min_size=1,
    max_size=30,
)


@settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(
    env_id=st.sampled_from(wipcart.ENV_IDS),
    params=param_sets(),
    pinned=param_sets(max_size=2),
    split=st.sampled_from([*SPLIT_NAMES, "validation"]),
    seed=st.integers(0, 2**31 - 1),
    sequence=actions,
)
def test_every_episode_ends_or_is_refused_with_a_value_error(
    env_id, params, pinned, split, seed, sequence
):
    try:
        env = gym.make(env_id, params=params)
        obs, info = env.reset(seed=seed, options={"split": split, "params": pinned})
    except ValueError:
        event("refused at make or reset")
        return  # refused, with a message (each message is tested in test_env_errors.py)
    space = env.observation_space
    assert np.all(np.isfinite(obs)) and space.contains(obs)
    for k in range(env.unwrapped.episode_steps + 1):
        action = np.array([sequence[k % len(sequence)]], dtype=np.float32)
        try:
            obs, reward, terminated, truncated, info = env.step(action)
        except ValueError:
            assert not np.isfinite(action).all()  # only a NaN/inf action is refused here
            event("NaN action refused")
            return
        assert np.all(np.isfinite(obs)) and space.contains(obs), obs
        assert math.isfinite(reward)
        assert info["physics_error"] == (not np.isfinite(info["tau_d"]).all())
        if info["physics_error"]:
            assert terminated
        if terminated or truncated:
            event("physics error" if info["physics_error"] else "ran to its end")
            return
    raise AssertionError("the episode ran past its registered length")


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
