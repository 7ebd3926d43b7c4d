"""MuJoCo physics of one wipcart scene: readings in the paper's coordinates and applied forces.

This layer knows nothing about rewards, references or Gymnasium (dm_control's
physics/task split). Conventions (the paper's):

- ``psi`` (rad): body pitch from the true vertical, positive leaning forward;
- ``theta_w`` (rad): absolute wheel angle = body pitch + wheel joint angle;
  the wheel displacement ``x = r_w theta_w`` (m) is what the encoder reports;
- ``tau_w`` (N m): motor torque, +tau_w on the wheel row, -tau_w on the body row;
- generalised disturbance ``d = [d_psi, d_theta]`` (N m) on the two rows of the
  paper's Eq. 3-4, computed from the external forces that really act.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import mujoco
import numpy as np

from wipcart.core.quantities import robot_weight_n
from wipcart.envs import model as scene
from wipcart.envs.geometry import GroundProfile

# The first and last of MuJoCo's warnings of a bad step: a bad position, velocity or
# acceleration (MuJoCo resets the state), and a bad control (beyond 1e10, e.g. a pulse of
# an absurd force: MuJoCo zeroes every control, the motor's too, and steps on).
BAD_STEP_WARNINGS = (int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADCTRL))


def _log_to_console_only() -> None:
    """MuJoCo's warnings (a blow-up's "Nan, Inf or huge value") go to the console only: by
    default MuJoCo also appends them to MUJOCO_LOG.TXT in the working folder, where every
    run would leave one. ``info["physics_error"]`` is the env's own report of a blow-up."""
    config = mujoco.MjLogConfig.get()
    if config.logto_file:
        config.logto_file = False
        config.set()


class Physics:
    """Model and data of one scene built from ``params`` (see :mod:`wipcart.envs.model`).

    Parameters
    ----------
    params : mapping
        Parameter dict keyed as in :mod:`wipcart.envs.params` (units in the keys).
    with_cart : bool
        Whether the scene has the cart and the grip.
    with_ramp : bool
        Whether the ground has the ramp (``ramp_slope_deg`` > 0 is also needed).
    integrator : str
        MuJoCo's integrator (``-v1``: ``"implicitfast"``, ``-v2``: ``"Euler"``).
    imu : bool
        Whether the model carries the IMU's gyro and accelerometer
        (:mod:`wipcart.envs.sensing`).
    """

    def __init__(
        self,
        params: Mapping[str, float],
        *,
        with_cart: bool,
        with_ramp: bool,
        integrator: str = "implicitfast",
        imu: bool = False,
    ) -> None:
        _log_to_console_only()
        self.with_cart = with_cart
        self.with_ramp = with_ramp
        self.model = scene.build_model(
            params, with_cart=with_cart, with_ramp=with_ramp, integrator=integrator, imu=imu
        )
        self.data = mujoco.MjData(self.model)
        m = self.model
        # Python ints: a list indexed with them is the cheapest read of a state entry.
        self.pitch_qposadr = int(m.jnt_qposadr[m.joint("pitch").id])
        self._qw = int(m.jnt_qposadr[m.joint("wheel").id])
        self._vp = int(m.jnt_dofadr[m.joint("pitch").id])
        self._vw = int(m.jnt_dofadr[m.joint("wheel").id])
        self._robot_body = m.body("robot").id
        if with_cart:
            self._cart_body = m.body("cart").id
            self._qcx = int(m.jnt_qposadr[m.joint("cart_x").id])
            self._vcx = int(m.jnt_dofadr[m.joint("cart_x").id])
            self._hand = m.site(scene.HAND_NAME).id
            self._handle = m.site(scene.HANDLE_NAME).id
        self.torque_limit_nm = float(m.actuator_ctrlrange[0, 1])
        d = self.data
        # Views into MjData's persistent buffers: reading them costs no lookups per step.
        self._qpos, self._qvel, self._ctrl = d.qpos, d.qvel, d.ctrl
        self._ten_length, self._ten_velocity = d.ten_length, d.ten_velocity
        self._pulse_ctrl = [m.actuator(name).id for name in scene.PULSE_SITES]
        self._axle_xpos = d.xpos[self._robot_body]
        if with_cart:
            self._hand_xpos = d.site_xpos[self._hand]
            self._handle_xpos = d.site_xpos[self._handle]
        # A view of the counters of a bad position, velocity, acceleration and control
        # (adjacent in mjtWarning): one read per step tells a blow-up.
        first, last = BAD_STEP_WARNINGS
        self._bad_step_counts = d.warning.number[first : last + 1]
        self._set_params(params)

    def _compiled_params(self, params: Mapping[str, float]) -> dict[str, float]:
        skip = scene.NON_MODEL_KEYS | set(scene.CART_KEYS)
        return {k: v for k, v in params.items() if k not in skip}

    def reset(self, params: Mapping[str, float]) -> bool:
        """Reset to the rest state with ``params``; False if they need a new model (build anew).

        The cart's parameters are written into the compiled model
        (:func:`~wipcart.envs.model.set_cart`) and those outside it (the grip limit, the test
        force) are kept here, so a new cart or force needs no recompilation; the robot, the
        ramp and the timing do.
        """
        if self._compiled_params(params) != self._compiled_params(self.params):
            return False
        if params["control_period_s"] != self.params["control_period_s"]:
            return False
        if self.with_cart and any(params[k] != self.params[k] for k in scene.CART_KEYS):
            scene.set_cart(self.model, params, self.data)
        mujoco.mj_resetData(self.model, self.data)
        self._set_params(params)
        return True

    def _set_params(self, params: Mapping[str, float]) -> None:
        self.params = dict(params)
        m = self.model
        self.n_substeps = round(params["control_period_s"] / m.opt.timestep)
        self.control_period_s = self.n_substeps * m.opt.timestep
        self.wheel_radius_m = params["wheel_radius_m"]
        self._weight_n = robot_weight_n(params)
        self._ground = GroundProfile(
            params if self.with_ramp and params["ramp_slope_deg"] > 0 else None
        )
        if self.with_cart:
            self._grip_k = params["grip_stiffness_npm"]
            self._grip_c = params["grip_damping_nspm"]
            self._grip_l0 = params["grip_reach_m"]
        self._pulses = (0.0, 0.0, 0.0)  # as set: robot force (N), its height (m), cart force (N)
        mujoco.mj_forward(m, self.data)

    # ------------------------------------------------------------------ readings
    @property
    def time_s(self) -> float:
        """Simulated time (s)."""
        return float(self.data.time)

    def robot_state(self) -> tuple[float, float, float, float]:
        """``(psi, theta_w, psi_dot, theta_w_dot)`` in rad and rad/s."""
        q, v = self._qpos, self._qvel
        psi = float(q[self.pitch_qposadr])
        dpsi = float(v[self._vp])
        return psi, psi + float(q[self._qw]), dpsi, dpsi + float(v[self._vw])

    def wheel_joint_rad(self) -> float:
        """The wheel's angle relative to the body (rad): what an encoder on the motor turns
        through (``theta_w - psi``)."""
        return self._qpos.item(self._qw)

    def is_finite(self) -> bool:
        """False once MuJoCo met a NaN/inf or huge position, velocity, acceleration or control.

        MuJoCo then resets the state to the model's rest pose (or, for a control,
        zeroes every control and steps on) and counts a warning; the counters are
        what tells a blow-up from a valid step.
        """
        return not any(self._bad_step_counts.tolist())

    def disturbance_nm(self) -> tuple[float, float]:
        """True generalised disturbance ``(d_psi, d_theta)`` (N m) on the rows of Eq. 3-4.

        The external forces that act on the robot, mapped to the two rows through the
        rolling kinematics ``x = r_w theta_w`` along the ground at the wheel's contact:
        the slope's gravity (``-W r_w sin alpha`` on the wheel row), the grip force at
        the hand and any force pulse on the body. It is not the model mismatch that a
        disturbance observer also sees (the nonlinear terms, the tyre's compliance).
        """
        return self.readings()[6:8]

    def grip_parts_n(self) -> tuple[float, float]:
        """The grip force's two parts (N, + push): the arms' spring ``-k (L - L0)`` and their
        damper ``-c dL/dt``; their sum is the grip force of :meth:`readings`."""
        spring = -self._grip_k * (self._ten_length.item(0) - self._grip_l0)
        return spring, -self._grip_c * self._ten_velocity.item(0)

    def readings(self) -> tuple[float, ...]:
        """Everything a step reports, read in one pass: ``(psi, theta_w, psi_dot,
        theta_w_dot, grip force N, slope rad, d_psi N m, d_theta N m, cart x m, cart
        velocity m/s, axle x m)``."""
        q, v = self._qpos.tolist(), self._qvel.tolist()
        psi, dpsi = q[self.pitch_qposadr], v[self._vp]
        theta, dtheta = psi + q[self._qw], dpsi + v[self._vw]
        ax, _, az = self._axle_xpos.tolist()
        r_w = self.wheel_radius_m
        alpha = self._ground.slope_at_contact(ax, az, r_w)
        # Horizontal pulse on the body axis, pulse_height above the axle.
        fx, height, _ = self._pulses
        fz = 0.0
        d_psi = fx * height * math.cos(psi) if fx else 0.0
        grip = cart_x = cart_v = 0.0
        if self.with_cart:
            spring, damper = self.grip_parts_n()
            grip = spring + damper
            hx, _, hz = self._hand_xpos.tolist()
            cx, _, cz = self._handle_xpos.tolist()
            dx, dz = cx - hx, cz - hz
            f = grip / (math.hypot(dx, dz) or 1.0)
            gx, gz = -f * dx, -f * dz  # force of the cart on the hand
            d_psi += (hz - az) * gx - (hx - ax) * gz
            fx += gx
            fz += gz
            cart_x, cart_v = q[self._qcx], v[self._vcx]
        sa = math.sin(alpha)
        d_theta = r_w * (fx * math.cos(alpha) + fz * sa) - self._weight_n * r_w * sa
        return psi, theta, dpsi, dtheta, grip, alpha, d_psi, d_theta, cart_x, cart_v, ax

    # ------------------------------------------------------------------ forces
    def set_pulses(self, robot_force_n: float, robot_height_m: float, cart_force_n: float) -> None:
        """Apply horizontal pulse forces (N) for the next step; zeros remove them.

        The robot force acts on the body axis ``robot_height_m`` above the axle (split
        between the two pulse actuators, :data:`wipcart.envs.model.PULSE_SITES`), the cart
        force at the cart's centre of mass.
        """
        pulses = (robot_force_n, robot_height_m, cart_force_n)
        if pulses == self._pulses:
            return  # most steps: nothing acts, as on the step before
        self._pulses = pulses
        share = robot_height_m / scene.PULSE_SPAN_M
        low, high = self._pulse_ctrl
        self._ctrl[low] = robot_force_n * (1.0 - share)
        self._ctrl[high] = robot_force_n * share
        if self.with_cart:
            self.data.xfrc_applied[self._cart_body, 0] = cart_force_n

    def pulse_points(self) -> list[tuple[np.ndarray, float]]:
        """``(world point, horizontal force N)`` of each pulse acting now, for drawing arrows."""
        d = self.data
        out = []
        force, h, _ = self._pulses
        if force:
            psi = float(self._qpos[self.pitch_qposadr])
            out.append(
                (
                    self._axle_xpos + h * np.array([math.sin(psi), 0.0, math.cos(psi)]),
                    force,
                )
            )
        if self.with_cart and d.xfrc_applied[self._cart_body, 0]:
            out.append((d.xipos[self._cart_body].copy(), float(d.xfrc_applied[self._cart_body, 0])))
        return out

    def step(self, torque_nm: float) -> None:
        """Hold ``torque_nm`` (clamped to the actuator's range) for one control period.

        MuJoCo's step is split at the state it returns: ``mj_step1`` (the position and
        velocity stages: body and site positions, the tendon's length and velocity,
        contacts) ends this step, ``mj_step2`` (forces, acceleration, integration) starts
        the next. The readings thus describe the returned state at no extra cost, and the
        trajectory is the one of ``mj_step`` bit for bit. Whoever writes the state or the
        model between steps calls ``mj_forward`` before the next one (as a reset does).
        """
        self._ctrl[0] = torque_nm
        m, d = self.model, self.data
        mujoco.mj_step2(m, d)
        if self.n_substeps > 1:
            mujoco.mj_step(m, d, self.n_substeps - 1)
        mujoco.mj_step1(m, d)
