"""The MuJoCo state of N worlds of one scene in one ``mujoco.batch.Batch``, read as arrays.

Each world keeps its :class:`~wipcart.envs.physics.Physics` (of the single env that resets
it): its model is the one the single env would step, its data the workspace of its reset.
The batch holds the worlds' integration states and steps them on its threads; this module
loads a world's state after its reset, writes the inputs of a step and reads the returned
state over all worlds at once, with the arithmetic of
:meth:`Physics.readings <wipcart.envs.physics.Physics.readings>` in the same order, so that
every reading is the single env's bit for bit.

Per-world models
----------------
``mujoco.batch`` gives simulations their own model values in two ways, which cannot be
combined in one batch:

- *expanded fields* (``Batch.expand``, ``Batch.set_const``): the batch's one compiled
  model, with per-world rows of chosen fields. The cart's parameters (mass, friction,
  drag, the friction drop) are such fields (:func:`wipcart.envs.model.set_cart` writes
  them into a compiled model), so a batch whose worlds share the robot, the ground and the
  timing runs on one model with the cart's fields expanded: the *shared* mode.
- *caller models* (``Batch.set_models``): each world on a model of its own. A ramp of
  another slope (the ``ood`` split draws it), or a robot or grip parameter pinned per
  episode, changes the compiled model beyond what expanding fields can reproduce (the
  ramp's boxes, their bounding volumes, the solver's constants), so the first world that
  needs such a model switches the batch to its worlds' own models: the *own-models* mode,
  for the rest of the batch's life (MuJoCo's physics ran 7 % slower on 16 models than
  on one, measured on PushCartRamp-v2, docs/vector.md). A model of another layout
  (``ramp_slope_deg`` pinned to 0 removes the ramp's geoms) cannot join a batch at all.

A persistent batch (one ``MjData`` per world) continues each step from the position and
velocity stages it computed at the returned state, as
:meth:`Physics.step <wipcart.envs.physics.Physics.step>` does with ``mj_step1`` /
``mj_step2``: the readings describe the returned state at no extra cost.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from wipcart.core.quantities import robot_weight_n
from wipcart.envs import model as scene
from wipcart.envs.geometry import GroundProfile
from wipcart.envs.physics import BAD_STEP_WARNINGS, Physics

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)
# The model fields set_cart writes before mj_setConst (the batch derives the rest per world
# with its set_const), and the one it overwrites after (the cart wheels' invweight0).
CART_INPUT_FIELDS = (
    "body_mass",
    "body_inertia",
    "dof_frictionloss",
    "dof_damping",
    "actuator_biasprm",
    "actuator_forcerange",
)
CART_AFTER_SETCONST = "dof_invweight0"
# The rows of BatchPhysics.readings, Physics.readings' values in its order.
READINGS = (
    "psi",
    "theta_w",
    "psi_dot",
    "theta_w_dot",
    "grip_force_n",
    "slope_rad",
    "d_psi",
    "d_theta",
    "cart_x_m",
    "cart_velocity_mps",
    "axle_x_m",
)
_GRIP, _SLOPE, _D_PSI, _D_THETA, _AXLE_X = (
    READINGS.index(k) for k in ("grip_force_n", "slope_rad", "d_psi", "d_theta", "axle_x_m")
)


def compiled_key(params: dict[str, float]) -> dict[str, float]:
    """The parameters that make a compiled model, beside the cart's (which
    :func:`~wipcart.envs.model.set_cart` writes into one) and those outside it."""
    skip = scene.NON_MODEL_KEYS | set(scene.CART_KEYS)
    return {k: v for k, v in params.items() if k not in skip}


def exact(fn: object, *columns: np.ndarray) -> np.ndarray:
    """``fn`` (a function of :mod:`math`) of each world's values, as a float array.

    NumPy's SIMD kernels of ``sin``, ``atan2``, ``hypot`` ... may round differently from
    the C library and Python's :mod:`math`, which the single env uses; element by element
    through :mod:`math` the results are the single env's bit for bit.
    """
    values = map(fn, *[c.tolist() for c in columns])  # type: ignore[call-overload]
    return np.fromiter(values, float, len(columns[0]))


class BatchPhysics:
    """The worlds' physics: one ``mujoco.batch.Batch`` over their states and models.

    Parameters
    ----------
    worlds : sequence of Physics
        Each world's physics after its construction (one scene: same layout).
    num_threads : int
        The batch's threads, the caller's included (``mujoco.batch`` releases the GIL).
    """

    def __init__(self, worlds: Sequence[Physics], num_threads: int) -> None:
        first = worlds[0]
        self.num_worlds = len(worlds)
        self.with_cart = first.with_cart
        self.n_substeps = first.n_substeps
        self.num_threads = num_threads
        self.shared = True
        self._key = compiled_key(first.params)
        self._models = [w.model for w in worlds]
        self._models_changed = False
        self._set_const: list[int] = []
        # The single env's addresses (Physics reads them from the model the same way).
        self.pitch_qposadr, self.wheel_qposadr = first.pitch_qposadr, first._qw
        self._vp, self._vw, self._robot = first._vp, first._vw, first._robot_body
        low, high = first._pulse_ctrl
        # The pulse actuators' columns of ctrl: a slice where adjacent (a cheaper write).
        self._pulse_columns = slice(low, high + 1) if high == low + 1 else [low, high]
        # The state row's columns a step reads (mj_getState's order: time, qpos, qvel, ...):
        # time, pitch and its rate, the wheel's joint and its rate, the cart's slide and its.
        qpos = mujoco.mj_stateSize(first.model, mujoco.mjtState.mjSTATE_TIME)
        qvel = qpos + first.model.nq
        pairs = [(self.pitch_qposadr, self._vp), (self.wheel_qposadr, self._vw)]
        if self.with_cart:
            pairs.append((first._qcx, first._vcx))
            # The hand's and the handle's x and z in a world's row of site_xpos.
            hand, handle = 3 * first._hand, 3 * first._handle
            self._grip_columns = np.array((hand, hand + 2, handle, handle + 2))
            self._cart_body = first._cart_body
        self._state_columns = np.array([0] + [c for q, v in pairs for c in (qpos + q, qvel + v)])
        n = self.num_worlds
        self.wheel_radius_m = np.zeros(n)
        self.torque_limit_nm = np.zeros(n)
        self._zeros, self._ones = np.zeros(n), np.ones(n)
        self._weight_r = np.zeros(n)  # weight (N) times wheel radius (m), as Physics.readings
        # The grip's -stiffness (N/m), -damping (N s/m) and rest length (m).
        self._neg_k, self._neg_c, self._rest = np.zeros(n), np.zeros(n), np.zeros(n)
        self._grounds: list[GroundProfile | None] = [None] * n
        self._ground_table: GroundTable | None = None
        self._batch = self._new_batch(first.model)
        if self.with_cart:
            for name in CART_INPUT_FIELDS:
                self._batch.expand(name)

    def _new_batch(self, model: mujoco.MjModel) -> mjbatch.Batch:
        b = mjbatch.Batch(model, self.num_worlds, self.num_threads, persistent=True)
        self._state, self.warning = b.state, b.warning
        self.qpos, self.qvel = b.bind("qpos"), b.bind("qvel")
        self.ctrl, self.time = b.bind("ctrl"), b.bind("time")
        self.xfrc = b.bind("xfrc_applied")
        self.xpos, self.site_xpos = b.bind("xpos"), b.bind("site_xpos")
        self.site_xmat, self.sensordata = b.bind("site_xmat"), b.bind("sensordata")
        self.ten_length, self.ten_velocity = b.bind("ten_length"), b.bind("ten_velocity")
        first, last = BAD_STEP_WARNINGS
        self._bad = slice(first, last + 1)
        return b

    # ------------------------------------------------------------------ resets
    def load(self, w: int, physics: Physics) -> None:
        """Take world ``w``'s state and model from its ``physics`` after a reset (applied to
        the batch by :meth:`commit`)."""
        if self.shared and compiled_key(physics.params) != self._key:
            self._to_own_models()
        self._models[w] = physics.model
        if self.shared:
            if self.with_cart:
                for name in CART_INPUT_FIELDS:
                    self._batch.expand(name)[w] = getattr(physics.model, name)
                self._set_const.append(w)
        else:
            self._models_changed = True
        d = physics.data
        mujoco.mj_getState(physics.model, d, self._state[w], _STATE)
        self.warning[w] = [(s.lastinfo, s.number) for s in d.warning]
        self._episode_params(w, physics)

    def _episode_params(self, w: int, physics: Physics) -> None:
        p = physics.params
        self.wheel_radius_m[w] = p["wheel_radius_m"]
        self._weight_r[w] = robot_weight_n(p) * self.wheel_radius_m[w]
        self.torque_limit_nm[w] = physics.torque_limit_nm
        if self.with_cart:
            self._neg_k[w], self._neg_c[w] = -physics._grip_k, -physics._grip_c
            self._rest[w] = physics._grip_l0
        ground = physics._ground if physics._ground._segments else None
        if ground is not self._grounds[w]:
            self._grounds[w] = ground
            self._ground_table = None if ground is None else GroundTable(self._grounds)

    def commit(self) -> None:
        """Apply the loads since the last call: the cart's derived constants per world (the
        batch's ``set_const``, then what :func:`~wipcart.envs.model.set_cart` writes after
        ``mj_setConst``), or the worlds' own models."""
        if self._set_const:
            ids = np.array(sorted(self._set_const))
            self._set_const = []
            self._batch.set_const(ids)
            rows = self._batch.expand(CART_AFTER_SETCONST)
            for w in ids.tolist():
                rows[w] = getattr(self._models[w], CART_AFTER_SETCONST)
        if self._models_changed:
            self._models_changed = False
            try:
                self._batch.set_models(self._models)
            except mujoco.FatalError as err:
                raise ValueError(
                    f"an episode's model does not fit the batch ({err}): every world of a "
                    "batch needs a model of one layout; ramp_slope_deg pinned to 0 removes "
                    "the ramp's geoms: pin a slope > 0, or make the vector env with "
                    "params={'ramp_slope_deg': 0.0} for every world"
                ) from None

    def _to_own_models(self) -> None:
        """Rebuild the batch on the worlds' own models (``set_models`` refuses a batch with
        expanded fields), carrying the states and warning counters over."""
        state, warning = self._state.copy(), self.warning.copy()
        self._batch = self._new_batch(self._models[0])
        self._state[:] = state
        self.warning[:] = warning
        self.shared = False
        self._set_const = []
        self._models_changed = True

    def model(self, w: int) -> mujoco.MjModel:
        """World ``w``'s model as the batch steps it (a copy)."""
        return self._batch.get_model(w)

    def data(self, w: int, data: mujoco.MjData) -> mujoco.MjData:
        """World ``w``'s whole ``MjData`` (derived fields too), written into ``data``."""
        return self._batch.get_data(w, data)

    # ------------------------------------------------------------------ steps
    def set_inputs(self, torque_nm: np.ndarray, pulse_ctrl: np.ndarray, cart_f: np.ndarray) -> None:
        """Every world's motor torque (N m) and pulses for the next step: the two pulse
        actuators' controls (N, a row per world: :meth:`Physics.set_pulses
        <wipcart.envs.physics.Physics.set_pulses>`' split of the robot force) and the cart
        force (N)."""
        ctrl = self.ctrl
        ctrl[:, 0] = torque_nm
        ctrl[:, self._pulse_columns] = pulse_ctrl
        if self.with_cart:
            self.xfrc[:, self._cart_body, 0] = cart_f

    def step(self, stepped: np.ndarray | None) -> np.ndarray | None:
        """One control period of the worlds ``stepped`` (a mask; None: all); return the mask
        of the worlds whose counters hold MuJoCo's warning of a bad state or control (see
        :meth:`Physics.is_finite <wipcart.envs.physics.Physics.is_finite>`), None if none
        does."""
        self._batch.step(stepped, nstep=self.n_substeps, stage=_VEL)
        counts = self.warning[:, self._bad, 1]
        return counts.any(axis=1) if np.count_nonzero(counts) else None

    def readings(self, robot_f: np.ndarray, robot_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`Physics.readings <wipcart.envs.physics.Physics.readings>` of every world
        under the robot pulses ``robot_f`` (N) at ``robot_h`` (m), and its time (s): a new
        ``(11, num_worlds)`` array, a row per reading (:data:`READINGS`), and a new array of
        times."""
        out = np.empty((len(READINGS), self.num_worlds))
        # One gather of the state's columns (a copy: the rows move with the next step).
        s = self._state.take(self._state_columns, axis=1).T
        out[0:3:2] = s[1:3]  # psi, psi_dot
        np.add(s[1:3], s[3:5], out[1:4:2])  # theta_w = psi + joint, and their rates
        axle = self.xpos[:, self._robot, ::2].T  # the axle's x and z (m), rows
        out[_AXLE_X] = axle[0]
        sa, ca = self._slopes(axle, out[_SLOPE])
        d_psi = out[_D_PSI]
        d_psi[:] = 0.0
        if np.count_nonzero(robot_f):
            pushed = np.flatnonzero(robot_f)
            d_psi[pushed] = robot_f[pushed] * robot_h[pushed] * exact(math.cos, s[1, pushed])
        fx, fz = robot_f, self._zeros  # fz: 0.0 + the grip's, as Physics.readings adds it
        if self.with_cart:
            lever, gx, gz = self._grip_force(axle, out[_GRIP])
            d_psi += lever
            fx, fz = fx + gx, fz + gz
            out[8:10] = s[5:7]  # the cart's slide and its rate
        else:
            out[_GRIP] = 0.0
            out[8:10] = 0.0
        r_w = self.wheel_radius_m
        np.subtract(r_w * (fx * ca + fz * sa), self._weight_r * sa, out[_D_THETA])
        return out, s[0]

    def _slopes(self, axle: np.ndarray, slope: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Write the ground's slope at each world's wheel contact (rad) into ``slope``, axle
        at ``axle`` (m, x and z rows); return its sine and cosine."""
        if self._ground_table is None:
            slope[:] = 0.0
            return self._zeros, self._ones  # sin(0.0), cos(0.0) of the flat ground, exactly
        alpha, sa, ca = self._ground_table.slopes(axle[0], axle[1], self.wheel_radius_m)
        slope[:] = alpha
        return sa, ca

    def _grip_force(
        self, axle: np.ndarray, grip: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Write the grip force (N, + push) into ``grip``; return the moment about the axle
        (N m) of the force of the cart on the hand, and that force (N, x and z), in every
        world."""
        length, velocity = self.ten_length[:, 0], self.ten_velocity[:, 0]
        np.add(self._neg_k * (length - self._rest), self._neg_c * velocity, grip)
        # The hand's and the handle's x and z (m), a row each.
        sites = self.site_xpos.reshape(self.num_worlds, -1).take(self._grip_columns, 1).T
        d = sites[2:4] - sites[0:2]  # handle - hand, x and z
        length = exact(math.hypot, d[0], d[1])
        if np.count_nonzero(length) < len(length):
            length[length == 0.0] = 1.0
        f = grip / length
        g = -f * d  # the force of the cart on the hand, x and z
        arm = sites[0:2] - axle  # hand - axle, x and z
        return arm[1] * g[0] - arm[0] * g[1], g[0], g[1]


class GroundTable:
    """:meth:`GroundProfile.slope_at_contact
    <wipcart.envs.geometry.GroundProfile.slope_at_contact>` of N worlds' grounds of one
    layout (the same number of segments), with the slope's sine and cosine, in the
    profile's arithmetic.

    Away from the ground's vertices the slope is its segment's, looked up as the profile
    looks it up (``bisect_right`` on the vertices' x), its sine and cosine tabulated with
    :mod:`math`; near one, the surface point nearest the axle among the five segments
    around it, as ``GroundProfile._nearest`` finds it.
    """

    def __init__(self, grounds: Sequence[GroundProfile | None]) -> None:
        # A world not yet reset (None) borrows another's ground until its reset.
        shown = next(g for g in grounds if g is not None)
        grounds = [shown if g is None else g for g in grounds]
        corners = np.array([g._corners for g in grounds])
        n, count = corners.shape
        self._corners = corners
        # Flat tables (one take a step reads them), a block of rows per world: the vertices'
        # x between -inf and inf; each segment's slope (rad), its sine and its cosine; the
        # segments (start x, z m, unit direction x, z, length m, slope rad) between _AROUND
        # segments on either side that are never nearest.
        padded = np.full((n, count + 2), np.inf)
        padded[:, 0] = -np.inf
        padded[:, 1:-1] = corners
        self._padded, self._padded_start = padded.reshape(-1), np.arange(n) * (count + 2)
        segments = np.array([g._segments for g in grounds])
        slope = segments[:, :, 5]
        trig = np.stack((slope, np.vectorize(math.sin)(slope), np.vectorize(math.cos)(slope)), -1)
        self._trig, self._trig_start = trig.reshape(-1, 3), np.arange(n) * (count + 1)
        table = np.empty((n, count + 1 + 2 * _AROUND, 6))
        table[:] = _NOWHERE
        table[:, _AROUND:-_AROUND] = segments
        self._segments = table.reshape(-1, 6)
        self._segments_start = np.arange(n) * table.shape[1]

    def slopes(
        self, ax: np.ndarray, az: np.ndarray, radius: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Slope (rad), its sine and cosine at each world's contact, axle at ``(ax, az)``
        (m), the wheel's ``radius`` (m)."""
        i = (self._corners <= ax[:, None]).sum(axis=1)  # bisect_right
        at = self._padded_start + i
        below, above = self._padded.take(at), self._padded.take(at + 1)
        near = (ax - below < radius) | (above - ax < radius)
        alpha, sa, ca = self._trig.take(self._trig_start + i, axis=0).T
        if np.count_nonzero(near):
            w = np.flatnonzero(near)
            a = self._nearest(w, ax[w], az[w], i[w])
            alpha[w], sa[w], ca[w] = a, exact(math.sin, a), exact(math.cos, a)
        return alpha, sa, ca

    def _nearest(self, w: np.ndarray, x: np.ndarray, z: np.ndarray, k: np.ndarray) -> np.ndarray:
        """The slope (rad) at the surface point nearest ``(x, z)`` (m) of worlds ``w``, among
        the segments ``k - 2`` to ``k + 2``; at a vertex, the normal's through it."""
        rows = (self._segments_start[w] + k)[:, None] + _SPAN  # k - 2 .. k + 2, padded
        sx, sz, ux, uz, length, slope = self._segments.take(rows, axis=0).transpose(2, 0, 1)
        x, z = x[:, None], z[:, None]
        t = (x - sx) * ux + (z - sz) * uz
        t = np.where(t > 0.0, t, 0.0)
        t = np.where(t < length, t, length)
        dx, dz = x - (sx + t * ux), z - (sz + t * uz)
        dist = dx * dx + dz * dz
        best = np.argmin(dist, axis=1)  # the first of equals, as the profile's strict <
        pick = (np.arange(len(w)), best)
        t, length = t[pick], length[pick]
        slope = slope[pick]
        vertex = np.flatnonzero(~((0.0 < t) & (t < length)))
        if vertex.size:
            slope[vertex] = exact(math.atan2, -dx[pick][vertex], dz[pick][vertex])
        return slope


_AROUND = 2  # the segments on either side of the one below the axle that the profile compares
_SPAN = np.arange(2 * _AROUND + 1)
# A segment that is never the nearest: far off, of no length (its squared distance, 1e300,
# stays finite).
_NOWHERE = (1e150, 0.0, 0.0, 0.0, 0.0, 0.0)
