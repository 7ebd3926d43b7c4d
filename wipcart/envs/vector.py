"""The batched env: N worlds of one scenario in one process, stepped by ``mujoco.batch``.

Glue only: :mod:`~wipcart.envs.batch_physics` holds the worlds' MuJoCo states and reads
them, :mod:`~wipcart.envs.batch_task` the pulses, the reference, the delay, the events and
the reward, :mod:`~wipcart.envs.batch_sensing` the IMU and the observation, each over all
worlds at once. A world resets through its own :class:`~wipcart.envs.env.WipCartEnv`
(the single env's reset, draws and checks, untouched); its steps run in the batch.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from wipcart.core.observation import N_STATE, OBSERVATION_NAMES
from wipcart.envs.batch_physics import BatchPhysics
from wipcart.envs.batch_sensing import BatchSensing
from wipcart.envs.batch_task import PULSES, BatchReward, BatchTask
from wipcart.envs.env import WipCartEnv
from wipcart.envs.vector_info import (
    StepInfo,
    check_autoreset_mode,
    check_count,
    check_hold,
    check_reset_mask,
    world_seeds,
)

_BUMP_ACTIVE, _BUMP_ONSET, _CTRL_LOW, _CTRL_HIGH, _EXTERNAL = (
    PULSES.index(k)
    for k in ("bump_active", "bump_onset", "ctrl_low", "ctrl_high", "external_force_n")
)


class WipCartVectorEnv(VectorEnv):
    r"""``num_envs`` worlds of one wipcart scenario, stepped together by ``mujoco.batch``.

    ## Description
    The single env (:class:`~wipcart.envs.env.WipCartEnv`, whose docstring is the manual of
    spaces, units, sensing, rewards, events and info) ``num_envs`` times over, in one
    process: every world's MuJoCo state is a row of one ``mujoco.batch.Batch``, stepped on
    ``num_threads`` threads with the GIL released, and the rest of a step (readings,
    sensing, reference, pulses, events, reward, info) is array code over the worlds.
    ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")`` makes it for
    every registered id (and, as Gymnasium does for an id with a vector entry point,
    ``gym.make_vec(id, num_envs=N)`` without a mode); keyword arguments are the single
    env's, plus ``num_threads``.

    ## Identity with the single env
    World ``k`` of a batch reset with ``seed=s`` is ``gym.make(id)`` reset with ``seed=s +
    k`` (or the ``k``-th of a list of seeds), bit for bit, step for step, across its
    autoresets: the same observations, rewards, flags and info (each value with its sign of
    zero); ``gym.make_vec(id, num_envs=N, vectorization_mode="sync")`` returns the same
    arrays. Tested on every id (``tests/test_vector_env.py``), at 1 and 2 threads
    (``mujoco.batch`` is bit-identical to stepping each world alone at any thread count).
    What makes it hold: a world's reset is its single env's; its physics runs on the model
    its single env would step (## Per-world models); the readings, the IMU's filter, the
    observation, the events and the reward are the single env's arithmetic in the same
    order, and its transcendental functions go through Python's :mod:`math` world by world
    (NumPy's SIMD kernels may round differently); each world draws its sensor noise from its
    own generator in the single env's order.

    ## Spaces
    ``observation_space``: ``Box(-high, high, (num_envs, 9), float32)``, one row per world
    (``single_observation_space`` is the single env's; names in ``observation_names``).
    ``action_space``: ``Box(-1, 1, (num_envs, 1), float32)``, a ``(num_envs,)`` array is
    accepted too; each world's action is its normalised wheel torque, checked, clipped and
    delayed as in the single env (a NaN, inf or non-number raises ``ValueError`` before any
    world steps; the action of a world that is autoresetting this step is ignored).

    ## Autoreset
    Gymnasium's ``AutoresetMode.NEXT_STEP`` (``metadata["autoreset_mode"]``), as
    ``SyncVectorEnv``: on the step after a world's episode ended (terminated or truncated),
    that world resets (unseeded: its generators continue, as ``env.reset()`` does) instead
    of stepping, and returns its first observation, reward 0, both flags False and its reset
    info. ``reset(options={"reset_mask": mask})`` resets the worlds of a boolean mask only.
    ``autoreset_mode="disabled"`` (``AutoresetMode.DISABLED``, as ``SyncVectorEnv`` takes
    it) leaves the resets to the caller, the convention of TorchRL: stepping a world whose
    episode ended, before a reset of it, raises ``gymnasium.error.ResetNeeded``.
    ``hold_ended=True`` (with ``"disabled"``) makes such a world wait instead, neither
    stepped nor reset, until ``reset(options={"reset_mask": ...})`` resets it: it returns its
    last observation, reward 0 and both flags False (its action ignored, its info entries
    its last state's). A caller that steps its worlds in blocks (an action repeat, episodes
    of unequal length) holds an ended world to the block's end with it, as wipcart's
    training on the batched env does.

    ## Episode End
    The single env's termination; truncated at the scenario's length and, as
    ``gym.make``'s ``TimeLimit``, after ``max_episode_steps`` steps (``make_vec`` passes
    the registered 1600 / 1400 / 1200; None: no limit beyond the scenario's).

    ## Info
    Gymnasium's vector info: each key of the single env's info maps to an array over the
    worlds (``tau_d``: ``(num_envs, 2)``; ``safety`` and ``reward_terms`` to dicts of
    arrays), beside a boolean mask ``_key`` of the worlds that have it (``reward_terms``'
    entries are absent for a world that reset this step; ``params``, ``sensing`` and
    ``bump_schedule`` are present for those worlds only).

    ## Per-world models
    Worlds that share the robot, the ground and the timing run on one compiled model whose
    cart fields are per world (``Batch.expand`` and ``set_const``, as
    :func:`~wipcart.envs.model.set_cart` writes them). The first episode whose model differs
    beyond the cart (the ``ood`` split's ramp slope on RampTraverse and PushCartRamp, a robot
    or grip parameter pinned per episode) moves the batch onto each world's own compiled
    model (``Batch.set_models``) for good (MuJoCo ran 7 % slower so on 16 worlds). A model
    of another layout (``ramp_slope_deg`` pinned to 0 removes the ramp) raises
    ``ValueError``: one batch holds one layout.

    ## Threads
    ``num_threads`` (1): the batch's threads, the caller's included. Each world steps on
    one thread at a time; more threads than worlds are not used. Results do not depend on
    the count.

    ## Arguments
    ``num_envs`` (>= 1), ``num_threads`` (>= 1), ``max_episode_steps`` (None or >= 1),
    ``autoreset_mode`` (``"next_step"`` by default, or ``"disabled"``; ``"same_step"`` is
    not implemented and raises ``ValueError``), ``hold_ended``
    (False; True needs ``"disabled"``) and every keyword argument of the single env
    (## Arguments of its manual), the same for all worlds; ``render_mode="rgb_array"`` makes
    ``render()`` return one frame per world.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 - VectorEnv's class attribute, copied per env
        "render_modes": ["rgb_array"],
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }
    observation_names: tuple[str, ...] = OBSERVATION_NAMES

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str = "push_cart_ramp",
        *,
        num_threads: int = 1,
        max_episode_steps: int | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        hold_ended: bool = False,
        **env_kwargs: Any,
    ) -> None:
        for name, value in (("num_envs", num_envs), ("num_threads", num_threads)):
            check_count(name, value)
        self.autoreset_mode = check_autoreset_mode(autoreset_mode)
        self.hold_ended = check_hold(hold_ended, self.autoreset_mode)
        if max_episode_steps is not None:
            check_count("max_episode_steps", max_episode_steps)
        self.num_envs = n = int(num_envs)
        self.worlds = [WipCartEnv(scenario, **env_kwargs) for _ in range(n)]
        first = self.worlds[0]
        self.render_mode = first.render_mode
        self.metadata = {**first.metadata, **self.metadata, "autoreset_mode": self.autoreset_mode}
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, n)
        self.action_space = batch_space(first.action_space, n)
        self.dt = first.dt
        self.episode_steps = first.episode_steps
        self.max_episode_steps = max_episode_steps
        self.physics = BatchPhysics([w.physics for w in self.worlds], int(num_threads))
        self.sensing = BatchSensing(first.sensors, first._imu, n)
        self.task = BatchTask.like(first, n, self.physics.n_substeps)
        self._reward = BatchReward(first.reward, n)
        high = np.tile(first.observation_space.high, (n, 1))
        self._bounds = (-high, high)  # the observations' float32 bounds, a row per world
        self._k = np.zeros(n, dtype=np.int64)  # control steps since the world's reset
        # Bounds on the counts' least and greatest, kept without NumPy: while every world
        # is past the action delay, or none has reached an episode limit, a step skips the
        # per-world checks of those.
        self._k_min = self._k_max = 0
        self._first_limit = min(self.episode_steps, max_episode_steps or self.episode_steps)
        self._over = np.zeros(n, dtype=np.int64)  # consecutive samples beyond the grip limit
        self._grip_limit = np.zeros(n)
        self._grip_samples = np.zeros(n, dtype=np.int64)
        self._last_obs = np.zeros((n, len(OBSERVATION_NAMES)), dtype=np.float32)
        self._last_readings = np.zeros((11, n))
        self._last_t = np.zeros(n)
        self._autoreset = np.zeros(n, dtype=bool)
        self._ones = np.ones(n)
        self._unclipped = np.zeros(n, dtype=bool)  # no world's action clipped (read only)
        self._unclipped.flags.writeable = False
        self._started = False
        self._info = StepInfo(n)
        # For render(): the pulses of each world's last step, and whether its state is still
        # its reset's (its single env's data holds it; the batch's has not computed it).
        self._acting = np.zeros((n, 3))
        self._fresh = np.ones(n, dtype=bool)

    @property
    def num_threads(self) -> int:
        """The batch's threads, the caller's included."""
        return self.physics.num_threads

    # ------------------------------------------------------------------ resets
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every world (or those of ``options["reset_mask"]``): world ``k`` with
        ``seed + k`` for an int seed, the ``k``-th of a list, unseeded for None;
        ``options`` (``split``, ``params``) go to every world's reset."""
        seeds = world_seeds(seed, self.num_envs)
        options = dict(options or {})
        mask = check_reset_mask(options.pop("reset_mask", None), self.num_envs)
        infos: dict[str, Any] = {}
        for w in np.flatnonzero(mask).tolist():
            _, info = self._reset_world(w, seed=seeds[w], options=options)
            infos = self._add_info(infos, info, w)
        self.physics.commit()
        self._k_min = 0
        self._autoreset[mask] = False
        self._started = True
        return self._last_obs.copy(), infos

    def _reset_world(
        self, w: int, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset world ``w`` by its single env and take its episode into the batch."""
        world = self.worlds[w]
        self.sensing.settle(w)
        obs, info = world.reset(seed=seed, options=options)
        self.physics.load(w, world.physics)
        self.sensing.load(w, world._sensing_rng, world.sensors, world._imu)
        self.task.load(w, world.task, world.delay)
        self._k[w] = self._over[w] = 0
        self._acting[w] = 0.0
        self._fresh[w] = True
        self._grip_limit[w] = world._grip_limit
        self._grip_samples[w] = world._grip_samples
        self._last_obs[w] = obs
        self._last_readings[:, w] = world._readings
        self._last_t[w] = world._time_s
        return obs, info

    @property
    def spec(self) -> EnvSpec | None:
        """The spec ``gym.make_vec`` gave (None if made directly)."""
        return self.__dict__.get("_spec")

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        # make_vec sets the spec once the env is built; each world then gets its id's spec,
        # as gym.make gives a single env, so that what looks a robot up by id (the tuned
        # controllers, a base of a residual) finds it.
        self._spec = value
        for world in self.worlds:
            world.spec = None if value is None else gym.spec(value.id)

    # ------------------------------------------------------------------ steps
    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every world, or reset those whose episode ended on the last step (``DISABLED``:
        refuse to step them, or with ``hold_ended`` hold them until their reset)."""
        if not self._started:
            raise gym.error.ResetNeeded("Cannot call step() before calling reset()")
        ended = self._autoreset
        idle = np.count_nonzero(ended) > 0
        if idle and self.autoreset_mode is AutoresetMode.DISABLED and not self.hold_ended:
            raise gym.error.ResetNeeded(
                f"worlds {np.flatnonzero(ended).tolist()} ended on the last step; with "
                "autoreset_mode DISABLED, reset them first: reset(options={'reset_mask': mask})"
            )
        resets = np.flatnonzero(ended).tolist() if idle and not self.hold_ended else []
        stepped = ~ended if idle else None  # None: every world steps
        a, clipped, pulses, torque = self._act(actions, stepped)
        reset_infos = [self._reset_world(w)[1] for w in resets]
        self.physics.commit()
        bad = self.physics.step(stepped)
        self._count_steps(stepped)
        error = np.zeros(self.num_envs, dtype=bool) if bad is None else bad
        if stepped is not None:
            error &= stepped
        keep = stepped if bad is None else ~error if stepped is None else stepped & ~error
        readings, t = self._readings(pulses[:, 0], pulses[:, 1], error, keep)
        ref = self.task.reference(t, self._k)
        obs = self._observe(readings, ref, keep)
        psi = readings[0]
        bump = pulses[:, _BUMP_ACTIVE : _BUMP_ONSET + 1] != 0.0  # a bump acts, one starts
        events, terminated, costly = self.task.events(
            psi,
            a,
            clipped=clipped,
            onset=bump[:, 1],
            cart_lost=self._count_grip(readings[4], stepped),
            physics_error=error,
        )
        info = self._truth(
            readings, t=t, ref=ref, pulses=pulses, bump=bump[:, 0], torque=torque, error=error
        )
        terms, reward = self._reward.terms(info["tracking_error"], a, psi, terminated)
        truncated = self._truncated(terminated)
        info.update(
            safety=events,
            physics_error=error,
            cost=costly.astype(np.float64),
            reward_terms=terms,
        )
        if idle:
            reward[ended] = 0.0
            terminated[ended] = truncated[ended] = False
        infos = self._info.build(info, stepped, resets, reset_infos, self._add_info)
        self._autoreset = terminated | truncated
        if self.hold_ended:
            self._autoreset |= ended  # they wait for their reset
        return obs, reward, terminated, truncated, infos

    def _act(
        self, actions: Any, stepped: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Check and delay the worlds' actions and write them and this step's pulses into
        the batch; return the acting actions, their clipping flags, the pulses (a row per
        world, :meth:`BatchTask.pulses <wipcart.envs.batch_task.BatchTask.pulses>`) and the
        motor torques (N m)."""
        a, clipped = self._check_actions(actions, stepped)
        k = self._k
        a, clipped = self.task.delayed(a, clipped, k, k_min=self._k_min)
        pulses = self.task.pulses(k)
        self._acting = pulses[:, :3]
        torque = a * self.physics.torque_limit_nm
        self.physics.set_inputs(torque, pulses[:, _CTRL_LOW : _CTRL_HIGH + 1], pulses[:, 2])
        return a, clipped, pulses, torque

    def _count_steps(self, stepped: np.ndarray | None) -> None:
        """Count a step of the worlds ``stepped`` (a mask; None: all): their control steps,
        and the bounds on the counts that spare a step the checks no world needs."""
        if stepped is None:
            self._fresh[...] = False
            self._k += 1
            self._k_min += 1
        else:
            self._fresh &= ~stepped
            self._k += stepped
            self._k_min = 0  # the worlds that reset instead start again at 0
        self._k_max += 1

    def _truth(
        self,
        readings: np.ndarray,
        *,
        t: np.ndarray,
        ref: np.ndarray,
        pulses: np.ndarray,
        bump: np.ndarray,
        torque: np.ndarray,
        error: np.ndarray,
    ) -> dict[str, Any]:
        """The ground truth of a step (:meth:`Task.step_info
        <wipcart.envs.task.Task.step_info>` of every world); ``tau_d`` NaN where the step
        blew up."""
        psi, theta, _, _, grip, slope, _, _, cart_x, cart_v, axle_x = readings
        x = self.physics.wheel_radius_m * theta
        tau_d = readings[6:8].T.copy()  # d_psi, d_theta
        tau_d[error] = np.nan
        x_ref = ref[0]
        return {
            "x": x,
            "x_ref": x_ref,
            "tracking_error": x_ref - x,
            "pitch_rad": psi,
            "tau_d": tau_d,
            "torque_nm": torque,
            "grip_force_n": grip,
            "cart_x_m": cart_x,
            "cart_velocity_mps": cart_v,
            "axle_x_m": axle_x,
            "slope_rad": slope,
            "bump_active": bump,
            "external_force_n": pulses[:, _EXTERNAL],
            "time_s": t,
        }

    def _truncated(self, terminated: np.ndarray) -> np.ndarray:
        """Truncated at the scenario's length (unless terminated), and after
        ``max_episode_steps`` steps (as ``TimeLimit``, terminated or not)."""
        if self._k_max >= self._first_limit:  # a bound: look at the counts themselves
            self._k_max = int(self._k.max())
        if self._k_max < self._first_limit:
            return np.zeros(self.num_envs, dtype=bool)
        truncated = (self._k >= self.episode_steps) & ~terminated
        if self.max_episode_steps is not None:
            truncated |= self._k >= self.max_episode_steps
        return truncated

    def _check_actions(
        self, actions: Any, stepped: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Each world's normalised action (float) and whether it was clipped to [-1, 1];
        ``ValueError`` for a non-number array, a wrong shape or a non-finite action of a
        world that steps (``stepped``, a mask; None: all)."""
        arr = np.asarray(actions)
        n = self.num_envs
        if arr.dtype.kind not in "fiu":
            raise ValueError(
                f"actions must be a number array of shape ({n}, 1) (each world's normalised "
                f"wheel torque), got dtype {arr.dtype}"
            )
        if arr.shape not in ((n, 1), (n,)):
            raise ValueError(
                f"actions must have shape ({n}, 1) or ({n},) (one normalised wheel torque per "
                f"world), got shape {arr.shape}"
            )
        a = arr.astype(np.float64).reshape(n)
        if stepped is not None:
            a[~stepped] = 0.0  # ignored: those worlds reset instead
        magnitude = np.abs(a)
        if np.count_nonzero(magnitude <= self._ones) == n:  # no NaN, nothing to clip
            return a, self._unclipped
        clipped = magnitude > 1.0
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(
                f"the actions of worlds {bad.tolist()} are not finite ({a[bad].tolist()}); "
                "wipcart rejects NaN/inf actions instead of passing them to the physics. "
                "Check the policy's output."
            )
        return np.clip(a, -1.0, 1.0), clipped

    def _readings(
        self,
        robot_f: np.ndarray,
        robot_h: np.ndarray,
        error: np.ndarray,
        keep: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Every world's readings (a row each, :data:`~wipcart.envs.batch_physics.READINGS`)
        and time (s) after the step; a world whose step blew up reports its last good state
        at its time, as the single env does. The worlds ``keep`` (a mask; None: all) make
        theirs the last good ones."""
        readings, t = self.physics.readings(robot_f, robot_h)
        if keep is None:
            # Copies: the arrays go out in the info, where a caller may write to them.
            self._last_readings = readings.copy()
            self._last_t = t.copy()
            return readings, t
        readings[:, error] = self._last_readings[:, error]
        self._last_readings[:, keep] = readings[:, keep]
        t[error] = self._last_t[error]
        self._last_t[keep] = t[keep]
        return readings, t

    def _observe(
        self, readings: np.ndarray, ref: np.ndarray, keep: np.ndarray | None
    ) -> np.ndarray:
        """The observations: sensed where ``keep`` (a mask; None: all), else the last one
        (a blow-up's, or the reset's of a world that reset instead of stepping)."""
        sensing = self.sensing
        normals = sensing.draw(keep)
        values = np.empty((len(OBSERVATION_NAMES), self.num_envs))
        if sensing.imu:
            sensing.estimate(normals, self.physics, keep, values)
        else:
            values[:N_STATE] = readings[:N_STATE]
        obs = sensing.observe(normals, values, ref, self.physics.wheel_radius_m, self._bounds)
        if keep is None:
            self._last_obs = obs.copy()
        else:
            obs[~keep] = self._last_obs[~keep]
            self._last_obs[keep] = obs[keep]
        return obs

    def _count_grip(self, grip: np.ndarray, stepped: np.ndarray | None) -> np.ndarray:
        """Whether each world lost its cart: its grip force (N) beyond the limit at
        ``grip_samples`` consecutive control samples (reset worlds start counting anew)."""
        over = (self._over + 1) * (np.abs(grip) > self._grip_limit)  # 0 where within
        if stepped is not None:
            over[~stepped] = 0
        self._over = over
        return over >= self._grip_samples

    # ------------------------------------------------------------------ the rest
    def render(self) -> tuple[np.ndarray | None, ...] | None:
        """One RGB frame (H x W x 3, uint8) per world, from the side camera."""
        if self.render_mode != "rgb_array":
            return None
        frames = []
        for w, world in enumerate(self.worlds):
            if not self._fresh[w]:
                self.physics.data(w, world.physics.data)
            world.physics.set_pulses(*self._acting[w].tolist())  # the arrows of its pulses
            frames.append(world.render())
        return tuple(frames)

    def close_extras(self, **kwargs: Any) -> None:
        """Close the worlds' renderers."""
        for world in self.worlds:
            world.close()
