"""The task of N worlds as arrays: pulses per step, the reference, the action delay, the
grip's slip, the safety events and the reward.

Each world's episode (its pulse schedule, its delay) is the one its single env drew at
the reset; this module tabulates it per world and evaluates a step of every world at
once with the arithmetic of :mod:`wipcart.envs.task` and :mod:`wipcart.envs.sensors`
(``ActionDelay``) in the same order, so that each world's reward, events and flags are
the single env's bit for bit.
"""

from __future__ import annotations

import numpy as np

from wipcart.envs.sensors import ActionDelay
from wipcart.envs.task import REWARD_TERMS, Reward, Task


class BatchTask:
    """Pulse tables, the reference and the action delay of ``num_worlds`` worlds.

    Parameters
    ----------
    task : Task
        One world's task (its scenario's reference move).
    num_worlds : int
        How many worlds.
    episode_steps : int
        The scenario's length in control periods; tables hold one entry more.
    step_times_s : sequence of float
        MuJoCo's clock after each number of control periods, 0 to ``episode_steps`` (s):
        the reference is tabulated at these times.
    max_delay_steps : int
        The longest action delay any episode may draw (control periods).
    """

    def __init__(
        self,
        task: Task,
        *,
        num_worlds: int,
        episode_steps: int,
        step_times_s: list[float],
        max_delay_steps: int,
    ) -> None:
        n, length = num_worlds, episode_steps + 1
        self._task = task
        self._rows = np.arange(n)
        # Per world and step: robot force (N), its height (m), cart force (N), whether a bump
        # acts, whether one starts (1.0 / 0.0): one gather a step reads them all.
        self._pulses = np.zeros((n, length, 5))
        self.times_s = np.array(step_times_s)
        self._reference = np.array([task.reference(t) for t in step_times_s])
        # An action delayed past the episode's end never acts: the queue need not be longer.
        # Its columns follow the batch's step count, which every world steps with but on the
        # step it resets (when its own count starts again at 0).
        self._ring = min(max_delay_steps, episode_steps) + 1
        self._queued = np.zeros((n, self._ring))
        self._queued_clipped = np.zeros((n, self._ring), dtype=bool)
        self._calls = 0
        self.delay_steps = np.zeros(n, dtype=np.int64)
        self._delay: int | None = 0  # the delay of every world, None if they differ

    def load(self, w: int, task: Task, delay: ActionDelay) -> None:
        """Take world ``w``'s pulse schedule and action delay after a reset."""
        table = self._pulses[w]
        table[:, :4] = task._per_step
        table[:, 4] = 0.0
        onsets = [k for k in task._bump_onsets if 0 <= k < len(table)]
        table[onsets, 4] = 1.0
        self.delay_steps[w] = delay.steps
        first = int(self.delay_steps[0])
        self._delay = first if (self.delay_steps == first).all() else None

    def pulses(self, k: np.ndarray) -> np.ndarray:
        """Every world's pulses on its control step ``k``, a row each: robot force (N), its
        height (m), cart force (N), a bump acts, a bump starts (1.0 / 0.0)."""
        return self._pulses[self._rows, k]

    def delayed(
        self, action: np.ndarray, clipped: np.ndarray, k: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Queue each world's ``action`` (with its clipping flag) given on its step ``k``;
        return those that act now (:meth:`ActionDelay.push
        <wipcart.envs.sensors.ActionDelay.push>`: zero for the first ``delay`` steps)."""
        delay = self._delay
        if delay == 0:
            return action, clipped
        ring, now = self._ring, self._calls
        self._calls = now + 1
        self._queued[:, now % ring] = action
        self._queued_clipped[:, now % ring] = clipped
        if delay is None:
            source = (now - self.delay_steps) % ring
            queued = self._queued[self._rows, source]
            queued_clipped = self._queued_clipped[self._rows, source]
            acting = k >= self.delay_steps
        else:
            queued = self._queued[:, (now - delay) % ring]
            queued_clipped = self._queued_clipped[:, (now - delay) % ring]
            acting = k >= delay
        return np.where(acting, queued, 0.0), acting & queued_clipped

    def reference(self, t_s: np.ndarray, k_done: np.ndarray) -> np.ndarray:
        """The reference (m, m/s, m/s^2; a row per world) at each world's time ``t_s`` (s),
        read from the table at ``k_done`` control periods where the clock is that entry's,
        else computed (a blow-up's last good time)."""
        k = np.minimum(k_done, len(self.times_s) - 1)
        ref = self._reference[k]
        other = self.times_s[k] != t_s
        if np.count_nonzero(other):
            for w in np.flatnonzero(other).tolist():
                ref[w] = self._task.reference(float(t_s[w]))
        return ref

    def events(
        self,
        psi_rad: np.ndarray,
        action: np.ndarray,
        *,
        clipped: np.ndarray,
        onset: np.ndarray,
        cart_lost: np.ndarray,
        physics_error: np.ndarray,
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        """:meth:`Task.events <wipcart.envs.task.Task.events>` of every world: the safety
        events of its step (``onset``: a bump starts), whether one ends the episode and
        whether one costs."""
        task = self._task
        tilt = np.abs(psi_rad)
        tilted = tilt > task.tilt_margin_rad
        fell = tilt > task.fall_pitch_rad
        saturated = clipped | (np.abs(action) >= 1.0)
        failed = fell | cart_lost | physics_error
        events = {
            "fall": fell,
            "tilt_margin": tilted,
            "torque_saturation": saturated,
            "cart_lost": cart_lost,
            "bump_onset": onset,
            "physics_error": physics_error,
        }
        return events, failed, failed | tilted | saturated


def reward_terms(
    reward: Reward, e_m: np.ndarray, action: np.ndarray, psi_rad: np.ndarray, failed: np.ndarray
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """:meth:`Reward.terms <wipcart.envs.task.Reward.terms>` of every world: the terms and
    the reward, their sum."""
    healthy = np.full(len(e_m), reward.healthy_reward)
    squared, cap = e_m * e_m, reward.tracking_cap_m**2
    tracking = -reward.tracking_weight * np.where(cap < squared, cap, squared)  # Python's min
    effort = -reward.effort_weight * action * action
    tilt = -reward.tilt_weight * psi_rad * psi_rad
    failure = np.where(failed, -reward.fall_penalty, 0.0)
    terms = dict(zip(REWARD_TERMS, (healthy, tracking, effort, tilt, failure), strict=True))
    return terms, healthy + tracking + effort + tilt + failure


def step_times_s(timestep_s: float, n_substeps: int, steps: int) -> list[float]:
    """MuJoCo's clock after 0 to ``steps`` control periods of ``n_substeps`` physics steps of
    ``timestep_s`` (s): it adds the timestep once per physics step."""
    t, times = 0.0, [0.0]
    for _ in range(steps):
        for _ in range(n_substeps):
            t += timestep_s
        times.append(t)
    return times
