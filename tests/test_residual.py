"""Residual composition: the base plus a scaled residual, what the learner sees, and the
training env's penalties, preview, fade and hold."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from wipcart.agents.config import load_config
from wipcart.agents.policies import LearnedPolicy
from wipcart.agents.residual import (
    SIGNAL_NAMES,
    ResidualComposer,
    make_composer,
    residual_settings,
)
from wipcart.agents.wrapper import ResidualWrapper
from wipcart.baselines import make
from wipcart.core.observation import OBSERVATION_NAMES
from wipcart.evaluation.metrics import episode_metrics
from wipcart.evaluation.rollout import rollout

from .conftest import run_episode


def test_zero_residual_reproduces_the_baseline_exactly():
    env = gym.make("wipcart/PushCartRamp-v1")
    baseline_obs, _, _ = run_episode(env, make("lqr_dob_ff", env), seed=3, steps=600)
    wrapped = ResidualWrapper(gym.make("wipcart/PushCartRamp-v1"), "lqr_dob_ff", scale=0.3)
    obs, _ = wrapped.reset(seed=3)
    seq = [obs[: len(OBSERVATION_NAMES)]]
    for _ in range(600):
        obs, *_ = wrapped.step(np.zeros(1, dtype=np.float32))
        seq.append(obs[: len(OBSERVATION_NAMES)])
    assert np.array_equal(np.array(seq), baseline_obs)


def test_residual_adds_scaled_torque_and_the_observer_sees_it():
    env = ResidualWrapper(
        gym.make("wipcart/ObserverTest-v1", randomize=False), "lqr_dob", scale=0.3
    )
    obs, _ = env.reset(seed=0)
    assert obs.shape == (len(OBSERVATION_NAMES) + len(SIGNAL_NAMES),)
    assert env.observation_space.contains(obs)
    for _ in range(150):  # before the known force (2 s): no disturbance at all
        obs, _, _, _, info = env.step(np.array([0.2], dtype=np.float32))
        assert info["residual_action"] == pytest.approx(0.3 * 0.2, abs=1e-6)
    # The baseline's observer integrates the applied torque, so 1.8 N m of residual
    # is not mistaken for a disturbance.
    assert abs(env.composer.base.signals["tau_d_hat_nm"][0]) < 0.1


def test_pure_rl_acts_alone():
    env = ResidualWrapper(gym.make("wipcart/ObserverTest-v1"), None)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.5], dtype=np.float32))
    assert info["torque_nm"] == pytest.approx(15.0)
    assert env.observation_space.shape == (len(OBSERVATION_NAMES),)


class _Scripted:
    """A stand-in for an SB3 model: a fixed, nonlinear function of the observation."""

    def __init__(self, space):
        self.observation_space = space

    def predict(self, obs, deterministic=True):
        return np.array([np.sin(0.7 * float(np.sum(obs)))], dtype=np.float32), None


class _Recorder(gym.Wrapper):
    def __init__(self, env):
        super().__init__(env)
        self.actions = []

    def step(self, action):
        self.actions.append(float(action[0]))
        return self.env.step(action)


@pytest.mark.parametrize("preview_s", [None, (0.2, 0.4)])
def test_evaluation_adapter_decides_exactly_as_the_training_wrapper(preview_s):
    # Two episodes of 2 s each: the preview (the move starts at 1 s) enters the scripted
    # model's decisions, and each episode restarts its clock.
    inner = _Recorder(gym.make("wipcart/PushCartRamp-v1"))
    wrapper = ResidualWrapper(inner, "lqr_dob_ff", scale=0.4, action_repeat=5, preview_s=preview_s)
    model = _Scripted(wrapper.observation_space)
    for seed in (5, 6):
        view, _ = wrapper.reset(seed=seed)
        for _ in range(40):
            view, *_ = wrapper.step(model.predict(view)[0])
    env = _Recorder(gym.make("wipcart/PushCartRamp-v1"))
    composer = ResidualWrapper(env, "lqr_dob_ff", scale=0.4, preview_s=preview_s).composer
    policy = LearnedPolicy(model, composer, action_repeat=5)
    for seed in (5, 6):
        obs, _ = env.reset(seed=seed)
        policy.reset()
        for _ in range(200):
            obs, *_ = env.step(policy(obs))
    assert len(inner.actions) == len(env.actions) == 400
    assert inner.actions == env.actions


def test_the_preview_shows_how_far_the_reference_moves_ahead():
    env = gym.make("wipcart/PullCart-v1")
    wrapped = ResidualWrapper(env, "lqr_dob_ff_tuned", scale=1.0, preview_s=(0.25, 0.5))
    n_obs = len(OBSERVATION_NAMES) + len(SIGNAL_NAMES)
    assert wrapped.observation_space.shape == (n_obs + 2,)
    r_w = env.unwrapped.physics.wheel_radius_m
    for seed in (0, 1):  # the second episode's clock starts again at its reset
        view, _ = wrapped.reset(seed=seed)
        views, x_ref = [view], [0.0]  # the reference at t = 0 (before its move at 1 s)
        for _ in range(700):
            view, _, _, _, info = wrapped.step(np.zeros(1, dtype=np.float32))
            views.append(view)
            x_ref.append(info["x_ref"])
        x_ref = np.array(x_ref)
        for k in (0, 70, 100, 120, 300, 450):  # before, at and during the move
            expected = (x_ref[[k + 25, k + 50]] - x_ref[k]) / r_w
            assert views[k][n_obs:] == pytest.approx(expected, rel=1e-6, abs=1e-7)
        # At 0.7 s the pull (from 1 s on) shows 0.5 s ahead, not yet 0.25 s ahead.
        assert views[70][n_obs] == 0.0
        assert views[70][n_obs + 1] < 0.0
        assert np.all(views[700][n_obs:] == 0.0)  # after the move: nothing ahead


def test_a_reference_only_residual_sees_the_same_on_every_cart():
    """residual_inputs="reference": the learner's view is the reference and its preview,
    the same at each step of two episodes with other carts (a learned feedforward cannot
    react to the state), while the full view differs between them."""
    views = {}
    for inputs in ("all", "reference"):
        env = gym.make("wipcart/PullCart-v1")
        wrapped = ResidualWrapper(
            env, "lqr_dob_ff_tuned", scale=1.0, preview_s=(0.25,), residual_inputs=inputs
        )
        runs = []
        for seed in (0, 1):
            view, info = wrapped.reset(seed=seed)
            steps = [view]
            for _ in range(300):
                view, *_ = wrapped.step(np.full(1, 0.1, dtype=np.float32))
                steps.append(view)
            runs.append((np.array(steps), info["params"]["cart_mass_kg"]))
        views[inputs] = runs
    (full0, mass0), (full1, mass1) = views["all"]
    assert mass0 != mass1 and not np.array_equal(full0, full1)
    (ref0, _), (ref1, _) = views["reference"]
    assert ref0.shape == (301, 4) and np.array_equal(ref0, ref1)
    reference = [OBSERVATION_NAMES.index(n) for n in OBSERVATION_NAMES if n.startswith("ref_")]
    assert np.array_equal(ref0[:, :3], full0[:, reference])
    assert np.array_equal(ref0[:, 3], full0[:, -1])  # the preview, last in both


def test_penalties_and_the_hold_shape_the_residual():
    def wrapper(**shaping):
        env = gym.make("wipcart/PushCartBump-v1")
        wrapped = ResidualWrapper(env, "lqr_dob_ff", scale=1.0, **shaping)
        wrapped.reset(seed=1)
        return wrapped

    plain = wrapper()
    shaped = wrapper(residual_penalty=2.0, cost_penalty=3.0, hold_zero=True)
    cost_steps = 0
    for k in range(1500):
        # Full-scale bang-bang first, so that the sum saturates (a safety event that costs),
        # then a small steady residual until the detector fires.
        a = np.array([(1.0 if (k // 3) % 2 else -1.0) if k < 30 else 0.1], dtype=np.float32)
        _, r0, *_ = plain.step(a)
        _, r1, terminated, truncated, info = shaped.step(a)
        if shaped.composer.base.signals["safe_hold"]:
            # A bump was detected: the residual stands back while the reference is held.
            _, _, _, _, info = shaped.step(a)
            assert info["residual_action"] == 0.0
            break
        # Identical so far, but for the penalties on the residual and on safety events.
        res, cost = info["residual_action"], info["cost"]
        assert r1 == pytest.approx(r0 - 2.0 * res**2 - 3.0 * cost, abs=1e-6)
        cost_steps += cost
        assert not (terminated or truncated)
    else:
        raise AssertionError("no bump was detected in the episode")
    assert cost_steps > 0  # the cost penalty was exercised


def test_the_fade_gives_the_base_the_motor_near_saturation():
    """fade_above g: the residual added is a * clip((1 - |base|) / (1 - g), 0, 1), all of it
    while the base asks for at most g of the torque limit, none when it asks for all."""
    wrapped = ResidualWrapper(
        gym.make("wipcart/PushCartRamp-v1"), "lqr_dob_ff", scale=1.0, fade_above=0.6
    )
    wrapped.reset(seed=2)
    seen = {"full": 0, "faded": 0, "none": 0}
    for k in range(400):
        # A bang-bang residual rocks the robot until the base asks for the whole motor.
        a = 1.0 if (k // 40) % 2 else -1.0
        base = wrapped.composer.base_action
        _, _, terminated, truncated, info = wrapped.step(np.array([a], dtype=np.float32))
        assert info["base_action"] == base
        share = min(1.0, max(0.0, (1.0 - abs(base)) / 0.4))
        expected = min(1.0, max(-1.0, base + a * share)) - base
        assert info["residual_action"] == pytest.approx(expected, abs=1e-6)
        seen["full" if share == 1.0 else "none" if share == 0.0 else "faded"] += 1
        if terminated or truncated:
            break
    assert seen["full"] > 0 and seen["faded"] > 0, seen  # both regimes were exercised
    assert seen["none"] == 0  # with the fade on, the rocking never takes the whole motor

    class Saturated:  # a base that asks for the whole motor: the residual adds nothing
        def __init__(self):
            self.signals = {"tau_d_hat_nm": [0.0], "theta_ff_rad": 0.0, "safe_hold": False}

        def __call__(self, obs):
            return np.array([-1.0])

    composer = ResidualComposer(Saturated(), 1.0, include_signals=True, fade_above=0.6)
    composer.observe(np.zeros(len(OBSERVATION_NAMES), dtype=np.float32))
    assert composer.compose(np.array([0.9]))[0] == -1.0
    for bad in (np.nan, np.inf):  # not clipped into a full-torque command
        with pytest.raises(FloatingPointError, match="non-finite action"):
            composer.compose(np.array([bad]))
    with pytest.raises(ValueError, match=r"fade_above must be a fraction of the torque limit"):
        ResidualWrapper(gym.make("wipcart/PushCartRamp-v1"), "lqr_dob_ff", fade_above=1.5)


def test_the_cost_penalty_charges_a_termination_for_the_steps_it_skips():
    c = 1.0
    plain = ResidualWrapper(gym.make("wipcart/PushCartRamp-v1"), "lqr_dob_ff", scale=1.0)
    shaped = ResidualWrapper(
        gym.make("wipcart/PushCartRamp-v1"), "lqr_dob_ff", scale=1.0, cost_penalty=c
    )
    limit = shaped.unwrapped.episode_steps  # the registered length, as the metric's
    plain.reset(seed=3)
    shaped.reset(seed=3)
    push = np.ones(1, dtype=np.float32)  # full forward torque on top of the base: it falls
    for t in range(1, limit + 1):  # noqa: B007 (t is the failure's step, read after the loop)
        _, r0, *_ = plain.step(push)
        _, r1, terminated, truncated, info = shaped.step(push)
        if terminated:
            break
        assert r1 == pytest.approx(r0 - c * info["cost"], abs=1e-9)
        assert not truncated
    else:
        raise AssertionError("a full-scale push did not end the episode")
    assert abs(info["pitch_rad"]) > 0.7  # a fall
    assert r1 == pytest.approx(r0 - c * info["cost"] - c * (limit - t), abs=1e-9)
    # Staying up earns more than -c on each of the limit - t + 1 steps left from this
    # decision (every upright step's reward is positive), so the fall never pays.
    assert r1 < -c * (limit - t + 1)


class _Pushing:
    """The base plus a constant residual ``push``, as a rollout policy (with its signals)."""

    def __init__(self, env: gym.Env, push: float) -> None:
        self.composer = make_composer(env, "lqr_dob_ff", 1.0, True)
        self.push = np.full(1, push, dtype=np.float32)

    def reset(self) -> None:
        self.composer.reset()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        self.composer.observe(obs)
        return self.composer.compose(self.push)

    @property
    def signals(self) -> dict:
        return self.composer.base.signals


# A missed bump; a false alarm (zero residual: the base's episode); a full push on top of
# the base, which falls before the bumps: each is met and missed, as the metric counts it.
@pytest.mark.parametrize(("seed", "push"), [(1, 0.0), (32, 0.0), (1, 1.0)])
def test_the_detector_penalty_charges_the_metrics_false_alarms_and_missed_bumps(seed, push):
    """The penalty charged on the episode's last step is p times the false alarms plus missed
    bumps that the metric counts on a rollout of the same policy."""
    env_id, p = "wipcart/PushCartBump-v1", 3.0
    env = gym.make(env_id)
    m = episode_metrics(rollout(env, _Pushing(env, push), seed=seed))
    mistakes = m["false_alarms"] + m["collisions_missed"]
    assert mistakes >= 1 and m["failed"] == (push != 0)
    plain = ResidualWrapper(gym.make(env_id), "lqr_dob_ff", scale=1.0)
    shaped = ResidualWrapper(gym.make(env_id), "lqr_dob_ff", scale=1.0, detector_penalty=p)
    plain.reset(seed=seed)
    shaped.reset(seed=seed)
    action = np.full(1, push, dtype=np.float32)
    done = False
    while not done:
        _, r0, *_ = plain.step(action)
        _, r1, terminated, truncated, _ = shaped.step(action)
        done = terminated or truncated
        assert r1 == (r0 - p * mistakes if done else r0)
    assert terminated == (push != 0)


def test_the_grip_penalty_charges_the_squared_excess_over_half_the_grip_limit():
    """Episode 11's grip passes half the 250 N limit on one step (214 N under the base):
    there, and only there, the reward is ``g (2 |F| / F_limit - 1)^2`` lower."""
    env_id, g = "wipcart/PushCartBump-v1", 4.0
    plain = ResidualWrapper(gym.make(env_id), "lqr_dob_ff", scale=1.0)
    shaped = ResidualWrapper(gym.make(env_id), "lqr_dob_ff", scale=1.0, grip_penalty=g)
    plain.reset(seed=11)
    _, info = shaped.reset(seed=11)
    limit = info["params"]["grip_force_limit_n"]
    action = np.zeros(1, dtype=np.float32)
    charged, done = [], False
    while not done:
        _, r0, *_ = plain.step(action)
        _, r1, terminated, truncated, info = shaped.step(action)
        done = terminated or truncated
        excess = max(0.0, 2.0 * abs(info["grip_force_n"]) / limit - 1.0)
        assert r1 == pytest.approx(r0 - g * excess**2, abs=1e-12)
        if excess:
            charged.append(r0 - r1)
    assert len(charged) == 1 and charged[0] > 1.0


def test_a_detector_penalty_for_a_base_without_a_detector_is_refused():
    with pytest.raises(ValueError, match=r"^detector_penalty charges .* base 'lqr' has none"):
        ResidualWrapper(gym.make("wipcart/PushCartBump-v1"), "lqr", detector_penalty=1.0)


def test_the_shipped_hold_zero_changes_nothing_on_a_base_without_a_detector():
    """The shipped ARS config zeroes the residual during the base's safe hold, for every
    base: on one without a detector (plain LQR) the hold never comes, so the same residual
    with and without ``hold_zero`` makes the same episode, step for step."""
    cfg = load_config("ars", "wipcart/PushCartBump-v1")
    assert cfg["hold_zero"]
    runs = []
    for hold_zero in (True, False):
        wrapped = ResidualWrapper(
            gym.make("wipcart/PushCartBump-v1"), "lqr", scale=0.5, hold_zero=hold_zero
        )
        view, _ = wrapped.reset(seed=3)
        steps = [view]
        for k in range(400):
            a = np.array([0.3 if (k // 25) % 2 else -0.3], dtype=np.float32)
            view, reward, terminated, truncated, info = wrapped.step(a)
            steps.append(np.append(view, [reward, info["residual_action"]]))
            if terminated or truncated:
                break
        runs.append(steps)
    assert len(runs[0]) == len(runs[1]) > 1
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a, b)
    assert any(step[-1] != 0.0 for step in runs[0][1:])  # the residual did act


@pytest.mark.parametrize("scale", [-1.0, 0.0, float("nan"), float("inf")])
def test_a_residual_scale_that_is_not_a_finite_positive_number_is_refused(scale):
    message = r"residual scale must be a finite number > 0 \(the residual's reach"
    with pytest.raises(ValueError, match=message):
        residual_settings("lqr_dob_ff", scale, True)
    with pytest.raises(ValueError, match=message):
        ResidualWrapper(gym.make("wipcart/PushCartRamp-v1"), "lqr_dob_ff", scale=scale)
