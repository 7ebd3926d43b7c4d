"""The task of N worlds as arrays: pulses per step, the reference, the action delay, the
grip's slip, the safety events and the reward.

Each world's episode (its pulse schedule, its delay) is the one its single env drew at
the reset; this module tabulates it per world and evaluates a step of every world at
once with the arithmetic of :mod:`wipcart.envs.task` and :mod:`wipcart.envs.sensors`
(``ActionDelay``) in the same order, so that each world's reward, events and flags are
the single env's bit for bit.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from wipcart.envs import model as scene
from wipcart.envs.sensors import ActionDelay
from wipcart.envs.task import REWARD_TERMS, Reward, Task

if TYPE_CHECKING:
    from wipcart.envs.env import WipCartEnv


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
        # Per world and step, the columns of PULSES: one gather a step reads them all.
        self._pulses = np.zeros((n, length, len(PULSES)))
        self._flat_pulses = self._pulses.reshape(n * length, len(PULSES))
        self._first_row = self._rows * length  # each world's first row in _flat_pulses
        # Per step: the reference (m, m/s, m/s^2) and MuJoCo's clock (s) it is tabulated at.
        self._reference = np.array([(*task.reference(t), t) for t in step_times_s], dtype=float)
        # An action delayed past the episode's end never acts: the queue need not be longer.
        # Its columns follow the batch's step count, which every world steps with but on the
        # step it resets (when its own count starts again at 0).
        self._ring = min(max_delay_steps, episode_steps) + 1
        # A row per call: each world's action (a column) queued on it.
        self._queued = np.zeros((self._ring, n))
        self._queued_clipped = np.zeros((self._ring, n), dtype=bool)
        self._calls = 0
        self.delay_steps = np.zeros(n, dtype=np.int64)
        self._delay: int | None = 0  # the delay of every world, None if they differ
        self._tilt_margin = np.full(n, task.tilt_margin_rad)
        self._fall_pitch = np.full(n, task.fall_pitch_rad)
        self._ones = np.ones(n)

    @classmethod
    def like(cls, world: WipCartEnv, num_worlds: int, n_substeps: int) -> BatchTask:
        """The task tables of ``num_worlds`` worlds like ``world``: its episode length,
        MuJoCo's clock at each of its steps, and the longest action delay its configuration
        draws."""
        delays = world.sensing_range.get("action_delay_steps")
        timestep_s = float(world.physics.model.opt.timestep)
        return cls(
            world.task,
            num_worlds=num_worlds,
            episode_steps=world.episode_steps,
            step_times_s=step_times_s(timestep_s, n_substeps, world.episode_steps),
            max_delay_steps=world.delay.steps if delays is None else int(delays[1]),
        )

    def load(self, w: int, task: Task, delay: ActionDelay) -> None:
        """Take world ``w``'s pulse schedule and action delay after a reset."""
        table = self._pulses[w]
        table[:, :4] = task._per_step
        table[:, _ONSET] = 0.0
        onsets = [k for k in task._bump_onsets if 0 <= k < len(table)]
        table[onsets, _ONSET] = 1.0
        # Physics.set_pulses' split of the robot force between the two pulse actuators, and
        # the external force of the info, in their arithmetic.
        robot_f, share = table[:, 0], table[:, 1] / scene.PULSE_SPAN_M
        table[:, _CTRL_LOW] = robot_f * (1.0 - share)
        table[:, _CTRL_HIGH] = robot_f * share
        table[:, _EXTERNAL] = robot_f + table[:, 2]
        self.delay_steps[w] = delay.steps
        first = int(self.delay_steps[0])
        self._delay = first if (self.delay_steps == first).all() else None

    def pulses(self, k: np.ndarray) -> np.ndarray:
        """Every world's pulses on its control step ``k``, a row each (:data:`PULSES`)."""
        return self._flat_pulses.take(self._first_row + k, axis=0)

    def delayed(
        self, action: np.ndarray, clipped: np.ndarray, k: np.ndarray, *, k_min: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Queue each world's ``action`` (with its clipping flag) given on its step ``k``
        (``k_min`` or later in every world); return those that act now
        (:meth:`ActionDelay.push <wipcart.envs.sensors.ActionDelay.push>`: zero for the
        first ``delay`` steps), views valid until the next call."""
        delay = self._delay
        if delay == 0:
            return action, clipped
        ring, now = self._ring, self._calls
        self._calls = now + 1
        self._queued[now % ring] = action
        self._queued_clipped[now % ring] = clipped
        if delay is None:
            source = (now - self.delay_steps) % ring
            queued = self._queued[source, self._rows]
            queued_clipped = self._queued_clipped[source, self._rows]
            acting = k >= self.delay_steps
        else:
            queued = self._queued[(now - delay) % ring]
            queued_clipped = self._queued_clipped[(now - delay) % ring]
            if k_min >= delay:  # every world's queue is full: its queued action acts
                return queued, queued_clipped
            acting = k >= delay
        return np.where(acting, queued, 0.0), acting & queued_clipped

    def reference(self, t_s: np.ndarray, k_done: np.ndarray) -> np.ndarray:
        """The reference (m, m/s, m/s^2; a column per world) at each world's time ``t_s``
        (s), read from the table at ``k_done`` control periods where the clock is that
        entry's, else computed (a blow-up's last good time)."""
        # mode="clip": a count past the table reads its last entry.
        ref = self._reference.take(k_done, axis=0, mode="clip").T
        other = ref[3] != t_s
        if np.count_nonzero(other):
            for w in np.flatnonzero(other).tolist():
                ref[:3, w] = self._task.reference(float(t_s[w]))
        return ref[:3]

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
        tilt = np.abs(psi_rad)
        tilted = tilt > self._tilt_margin
        fell = tilt > self._fall_pitch
        saturated = clipped | (np.abs(action) >= self._ones)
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


class BatchReward:
    """:meth:`Reward.terms <wipcart.envs.task.Reward.terms>` of ``num_worlds`` worlds, its
    weights held as arrays over the worlds (NumPy costs less on two arrays of one shape
    than on an array and a scalar)."""

    def __init__(self, reward: Reward, num_worlds: int) -> None:
        def full(value: float) -> np.ndarray:
            return np.full(num_worlds, value)

        self._healthy = full(reward.healthy_reward)
        self._cap = full(reward.tracking_cap_m**2)
        self._tracking = full(-reward.tracking_weight)
        self._effort = full(-reward.effort_weight)
        self._tilt = full(-reward.tilt_weight)
        self._failure = -reward.fall_penalty

    def terms(
        self, e_m: np.ndarray, action: np.ndarray, psi_rad: np.ndarray, failed: np.ndarray
    ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The terms and the reward, their sum, of every world."""
        healthy = self._healthy.copy()
        # Python's min(e^2, cap^2) is np.minimum: both give e^2 on a tie and NaN for a NaN e^2.
        tracking = e_m * e_m
        np.minimum(tracking, self._cap, out=tracking)
        tracking *= self._tracking
        effort = self._effort * action
        effort *= action
        tilt = self._tilt * psi_rad
        tilt *= psi_rad
        failure = np.zeros(len(e_m))
        failure[failed] = self._failure
        total = healthy + tracking
        total += effort
        total += tilt
        total += failure
        terms = dict(zip(REWARD_TERMS, (healthy, tracking, effort, tilt, failure), strict=True))
        return terms, total


def step_times_s(timestep_s: float, n_substeps: int, steps: int) -> list[float]:
    """MuJoCo's clock after 0 to ``steps`` control periods of ``n_substeps`` physics steps of
    ``timestep_s`` (s): it adds the timestep once per physics step."""
    t, times = 0.0, [0.0]
    for _ in range(steps):
        for _ in range(n_substeps):
            t += timestep_s
        times.append(t)
    return times


# The columns of BatchTask's pulse table, per world and step: the task's pulses (robot force
# N, its height m, cart force N, a bump acts 1.0 / 0.0), a bump starts (1.0 / 0.0), the two
# pulse actuators' controls (N) and the external force of the info (N).
PULSES = (
    "robot_force_n",
    "robot_height_m",
    "cart_force_n",
    "bump_active",
    "bump_onset",
    "ctrl_low",
    "ctrl_high",
    "external_force_n",
)
_ONSET, _CTRL_LOW, _CTRL_HIGH, _EXTERNAL = (
    PULSES.index(k) for k in ("bump_onset", "ctrl_low", "ctrl_high", "external_force_n")
)
