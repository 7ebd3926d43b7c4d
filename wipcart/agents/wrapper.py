"""The training env of a residual: the learned action composed with a baseline's torque
(:class:`wipcart.agents.residual.ResidualComposer`) and the reward the learner is trained
on, the env's reward less the configured penalties (docs/learned.md, "Learned controllers")."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from wipcart.agents.residual import make_composer
from wipcart.baselines import VARIANTS
from wipcart.core.checks import check_non_negative
from wipcart.evaluation.metrics import bumps_starting, match_alarms


def check_detector_penalty(penalty: float, base: str | None) -> None:
    """Refuse a ``detector_penalty`` for a base without a collision detector (ValueError).

    ``hold_zero`` needs no such check: on such a base the hold it waits for never comes,
    so it holds vacuously, and the shipped configs turn it on for every base."""
    if penalty and (base not in VARIANTS or not VARIANTS[base].detector):  # also your own
        raise ValueError(
            f"detector_penalty charges the base's collision detector, and base {base!r} has"
            " none: use a base with a detector (lqr_dob_ff, lqr_dob_ff_tuned, ...) or"
            " detector_penalty 0"
        )


class EpisodeShaping:
    """The reward a residual learner is trained on, for one world's episode: the env's
    reward less the penalties of :class:`ResidualWrapper` (its docstring defines them).

    :class:`ResidualWrapper` holds one and the batched residual
    (:class:`~wipcart.agents.vector_residual.ResidualVectorEnv`) one per world, so a world
    of the batch is shaped with the single env's arithmetic, operation for operation.

    Parameters
    ----------
    penalties : mapping of str to float
        ``residual_penalty``, ``cost_penalty``, ``detector_penalty`` and ``grip_penalty``
        (each >= 0; ValueError otherwise).
    episode_steps : int
        The env's registered episode length (control steps), over which a failure is scored.
    dt_s : float
        The env's control period (s).
    """

    def __init__(self, penalties: dict[str, float], *, episode_steps: int, dt_s: float) -> None:
        for name, value in penalties.items():
            check_non_negative(name, value)
        self.residual_penalty = float(penalties["residual_penalty"])
        self.cost_penalty = float(penalties["cost_penalty"])
        self.detector_penalty = float(penalties["detector_penalty"])
        self.grip_penalty = float(penalties["grip_penalty"])
        self.episode_steps, self.dt_s = int(episode_steps), float(dt_s)
        self._elapsed_steps = 0
        self._grip_limit_n = 1.0
        self._bump_schedule: list[dict[str, Any]] = []
        self._alarm_times_s: list[float] = []
        self._time_s = 0.0

    def reset(
        self, time_s: float, bump_schedule: list[dict[str, Any]], grip_limit_n: float
    ) -> None:
        """A new episode: its reset's clock (s), bump schedule and grip-force limit (N)."""
        self._elapsed_steps = 0
        self._bump_schedule = bump_schedule
        self._alarm_times_s = []
        self._time_s = time_s
        self._grip_limit_n = grip_limit_n

    def record_alarm(self, alarm: bool) -> None:
        """Before an env step: whether the base's collision detector raised its alarm on the
        observation the step acts on (recorded only under ``detector_penalty``)."""
        if self.detector_penalty and alarm:
            # Kept with the time of the observation that raised it, as the metric does.
            self._alarm_times_s.append(self._time_s)

    def add(self, total: float, reward: float, residual: float, step: dict[str, Any]) -> float:
        """``total`` plus one env step's shaped reward: ``reward`` (the env's), ``residual``
        (the normalised torque the residual added) and ``step``, the step's ``terminated``,
        ``truncated``, ``cost``, ``grip_force_n`` (N) and ``time_s`` (s)."""
        self._elapsed_steps += 1
        self._time_s = step["time_s"]
        total += reward - self.residual_penalty * residual * residual
        total -= self.cost_penalty * step["cost"]
        if self.grip_penalty:
            excess = 2.0 * abs(step["grip_force_n"]) / self._grip_limit_n - 1.0
            if excess > 0.0:
                total -= self.grip_penalty * excess * excess
        if step["terminated"] and self.cost_penalty:
            skipped = self.episode_steps - self._elapsed_steps
            total -= self.cost_penalty * max(skipped, 0)
        if step["terminated"] or step["truncated"]:
            total -= self.detector_penalty * self.detector_mistakes(step["terminated"])
        return total

    def detector_mistakes(self, failed: bool = False) -> int:
        """The base detector's false alarms and missed bumps so far in the episode, as the
        metric counts them: after a failure (``failed``) the bumps the episode's registered
        length still held count as missed. 0 without ``detector_penalty``, which records no
        alarms."""
        if not self.detector_penalty:
            return 0
        met, false_alarms = match_alarms(
            np.asarray(self._alarm_times_s), self._bump_schedule, self._time_s
        )
        missed = sum(1 for _, hits in met if len(hits) == 0)
        if failed:
            missed += bumps_starting(
                self._bump_schedule, self._time_s, self.episode_steps * self.dt_s
            )
        return false_alarms + missed


class ResidualWrapper(gym.Wrapper):
    """Gymnasium wrapper: the agent's action is a residual on ``base``'s action.

    The baseline runs every env step; the learned residual is held for
    ``action_repeat`` steps (the rewards of those steps are summed), which
    shortens the horizon the learner must assign credit over without slowing
    the balance loop. ``info["base_action"]`` and ``info["residual_action"]``
    record both parts of the last step. A zero action reproduces the baseline
    exactly. ``residual_penalty`` ``w`` subtracts ``w a_res^2`` per env step from the
    reward, ``a_res`` the normalised torque the residual really added (a penalty on the
    residual's size, Johannink et al. 2019); ``cost_penalty`` ``c`` subtracts ``c`` on every
    env step with a safety event (``info["cost"]``: tilt margin, saturation, failure), a
    fixed-multiplier stand-in for a constrained learner, and charges a termination ``c``
    for each step it skips of the episode's registered length (``env.unwrapped.episode_steps``,
    over which the metric scores a failure): a costly upright step earns more than
    ``-c`` (the env keeps every upright step's reward positive), so ending the episode
    early never pays even when staying up would cost on every step.
    ``detector_penalty`` ``p`` charges the safety events the env cannot see, the base's
    collision detector's: ``p`` for each false alarm and each missed bump, matched to the
    episode's bump schedule by the metric's rule
    (:func:`wipcart.evaluation.metrics.match_alarms`; after a failure, the bumps the episode
    did not live to meet count as missed) and subtracted on the episode's last step, when
    the matching is final (an alarm up to 1 s after a bump still belongs to it).
    ``grip_penalty`` ``g`` subtracts ``g h^2`` per env step with
    ``h = max(0, 2 |F_grip| / F_limit - 1)``: nothing while the grip force is under half the
    limit at which the cart is lost (``grip_force_limit_n``), ``g`` at the limit; a dense
    warning of the rare lost cart that the termination charges (nothing without a cart).
    ``hold_zero``, ``preview_s``, ``residual_inputs`` and ``fade_above`` as in
    :class:`~wipcart.agents.residual.ResidualComposer` and
    :func:`~wipcart.agents.residual.make_composer`.
    """

    def __init__(
        self,
        env: gym.Env,
        base: str | None,
        *,
        scale: float = 0.3,
        include_signals: bool = True,
        action_repeat: int = 1,
        hold_zero: bool = False,
        residual_penalty: float = 0.0,
        cost_penalty: float = 0.0,
        preview_s: Sequence[float] | None = None,
        residual_inputs: str = "all",
        fade_above: float | None = None,
        detector_penalty: float = 0.0,
        grip_penalty: float = 0.0,
    ) -> None:
        super().__init__(env)
        if int(action_repeat) != action_repeat or action_repeat < 1:
            raise ValueError(f"action_repeat must be an integer >= 1, got {action_repeat!r}")
        u = env.unwrapped
        penalties = {
            "residual_penalty": residual_penalty,
            "cost_penalty": cost_penalty,
            "detector_penalty": detector_penalty,
            "grip_penalty": grip_penalty,
        }
        self.shaping = EpisodeShaping(penalties, episode_steps=u.episode_steps, dt_s=u.dt)
        self.composer = make_composer(
            env,
            base,
            scale,
            include_signals,
            hold_zero=hold_zero,
            preview_s=preview_s,
            inputs=residual_inputs,
            fade_above=fade_above,
        )
        check_detector_penalty(detector_penalty, base)
        self.action_repeat = int(action_repeat)
        self.observation_space = self.composer.observation_space(env.observation_space)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.composer.reset()
        view = self.composer.observe(obs)
        self.shaping.reset(
            info["time_s"], info["bump_schedule"], info["params"]["grip_force_limit_n"]
        )
        return view, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        total = 0.0
        for _ in range(self.action_repeat):
            env_action = self.composer.compose(action)
            base_action = self.composer.base_action
            self.shaping.record_alarm(self.alarm_raised())
            obs, reward, terminated, truncated, info = self.env.step(env_action)
            residual = float(env_action[0]) - base_action
            step = {"terminated": terminated, "truncated": truncated, **info}
            total = self.shaping.add(total, float(reward), residual, step)
            view = self.composer.observe(obs)
            if terminated or truncated:
                break
        info["base_action"] = base_action
        info["residual_action"] = residual
        return view, total, terminated, truncated, info

    def alarm_raised(self) -> bool:
        """Whether the base's detector raised its alarm on the last observation (read only
        under ``detector_penalty``, whose check ensures the base has a detector)."""
        return bool(self.shaping.detector_penalty) and self.composer.base.signals["detector_alarm"]

    def detector_mistakes(self, failed: bool = False) -> int:
        """:meth:`EpisodeShaping.detector_mistakes` of the episode so far."""
        return self.shaping.detector_mistakes(failed)
