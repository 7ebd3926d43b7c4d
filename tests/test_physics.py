"""The MuJoCo model against the paper's analytic model, statics, friction and disturbances."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from wipcart.baselines.linear_model import LinearModel
from wipcart.baselines.lqr import lqr_gains
from wipcart.calibration.factory import controller as make
from wipcart.core.quantities import GRAVITY_MPS2
from wipcart.envs import model as scene
from wipcart.envs import params as P
from wipcart.envs.physics import Physics


def _settled_upright(physics: Physics) -> None:
    """Let the tyre settle into its contact while pitch and wheel are held at zero."""
    m, d = physics.model, physics.data
    held = [m.joint(n).qposadr[0] for n in ("root_x", "pitch", "wheel")]
    for _ in range(3000):
        d.qpos[held] = 0.0
        d.qvel[:] = 0.0
        mujoco.mj_step(m, d)
    d.qpos[held] = 0.0
    d.qvel[:] = 0.0


def test_finite_difference_linearisation_matches_analytic_model():
    """mjd_transitionFD of the robot alone, in the paper's coordinates, vs A and B (3 %)."""
    p = P.nominal()
    physics = Physics(p, with_cart=False, with_ramp=False)
    _settled_upright(physics)
    m, d = physics.model, physics.data
    a_full = np.zeros((2 * m.nv, 2 * m.nv))
    b_full = np.zeros((2 * m.nv, m.nu))
    mujoco.mjd_transitionFD(m, d, 1e-6, True, a_full, b_full, None, None)
    # Tangent state [x, z, pitch, wheel, vx, vz, vpitch, vwheel]; rolling x = r_w theta_w and
    # theta_w = pitch + wheel map the paper's [psi, theta_w, psi_dot, theta_w_dot] in and out.
    r_w = p["wheel_radius_m"]
    embed = np.zeros((8, 4))
    embed[0, 1] = embed[4, 3] = r_w
    embed[2, 0] = embed[6, 2] = 1.0
    embed[3, 0] = embed[7, 2] = -1.0
    embed[3, 1] = embed[7, 3] = 1.0
    reduce = np.zeros((4, 8))
    reduce[0, 2] = reduce[1, 2] = reduce[1, 3] = 1.0
    reduce[2, 6] = reduce[3, 6] = reduce[3, 7] = 1.0
    a_d = reduce @ a_full @ embed
    b_d = reduce @ b_full[:, [m.actuator("wheel_motor").id]]
    h = m.opt.timestep
    # MuJoCo's semi-implicit Euler: v+ = v + h a(q, v), so the continuous-time rows of the
    # accelerations are (A_d - [0 I]) / h exactly (a matrix logarithm would add O(h) terms).
    a_c = (a_d[2:] - np.hstack([np.zeros((2, 2)), np.eye(2)])) / h
    b_c = b_d[2:] / h
    model = LinearModel.from_params(p)
    ref_a, ref_b = model.A[2:], model.B[2:]
    nonzero = ref_a != 0
    assert nonzero.sum() == 6  # theta_w never enters: structural zeros stay out of the check
    np.testing.assert_allclose(a_c[nonzero], ref_a[nonzero], rtol=0.03)
    np.testing.assert_allclose(a_c[~nonzero], 0.0, atol=1e-6)
    np.testing.assert_allclose(b_c, ref_b, rtol=0.03)


@pytest.mark.parametrize("slope_deg", [5.0, 10.0])
def test_standing_on_a_slope_leans_as_statics_predict(slope_deg):
    p = P.nominal({"ramp_slope_deg": slope_deg, "ramp_start_m": -3.0})
    physics = Physics(p, with_cart=False, with_ramp=True)
    d = physics.data
    m = physics.model
    # Start on the ramp: lift the axle onto the slope, where its contact height is r_w / cos a.
    alpha = math.radians(slope_deg)
    d.qpos[m.joint("root_z").qposadr[0]] = 3.0 * math.tan(alpha) + p["wheel_radius_m"] * (
        1 / math.cos(alpha) - 1
    )
    mujoco.mj_forward(m, d)
    # A stiff holder settles in a few seconds; the lean at rest does not depend on the gains.
    gains = lqr_gains(LinearModel.from_params(p), q_diag=[100.0, 100.0, 1.0, 1.0])
    x0 = np.array(physics.robot_state())
    for _ in range(1000):
        x = np.array(physics.robot_state()) - np.array([0, x0[1], 0, 0])
        torque_nm = float(gains @ x)
        physics.step(torque_nm)
    psi, _, dpsi, dthw = physics.robot_state()
    assert abs(dpsi) < 1e-4 and abs(dthw) < 1e-3  # at rest
    predicted = math.asin(
        (p["body_mass_kg"] + p["wheel_mass_kg"])
        * p["wheel_radius_m"]
        * math.sin(alpha)
        / (p["body_mass_kg"] * p["com_height_m"])
    )
    assert psi == pytest.approx(predicted, rel=0.02)
    # The true generalised disturbance on a slope is the wheel row only.
    d_psi, d_theta = physics.disturbance_nm()
    weight = (p["body_mass_kg"] + p["wheel_mass_kg"]) * GRAVITY_MPS2
    assert d_psi == 0.0
    assert d_theta == pytest.approx(-weight * p["wheel_radius_m"] * math.sin(alpha))
    # At rest the motor holds exactly that disturbance (the wheel row's statics in MuJoCo;
    # measured 9e-6 off, what the holder has not settled yet).
    assert torque_nm == pytest.approx(-d_theta, rel=1e-4)


def _cart_motion(physics: Physics) -> tuple[float, float]:
    """The cart's displacement from its start (m) and its velocity (m/s), as a step reports."""
    *_, cart_x_m, cart_velocity_mps, _ = physics.readings()
    return cart_x_m, cart_velocity_mps


def _push_cart(force_n: float, steps: int = 300) -> tuple[np.ndarray, np.ndarray, dict]:
    """Push the cart alone (grip spring removed) with ``force_n`` from step 50 on."""
    p = P.nominal({"ramp_slope_deg": 0.0})
    physics = Physics(p, with_cart=True, with_ramp=False)
    physics.model.tendon_stiffness[0] = 0.0
    physics.model.tendon_damping[0] = 0.0
    mujoco.mj_forward(physics.model, physics.data)  # a changed model: before the next step
    xs, vs = [], []
    for k in range(steps):
        physics.set_pulses(0.0, 0.0, force_n if k >= 50 else 0.0)
        physics.step(0.0)
        x, v = _cart_motion(physics)
        xs.append(x)
        vs.append(v)
    return np.array(xs), np.array(vs), p


@pytest.mark.parametrize("wheel_inertia", [0.02, 0.032061583077629, 1e-5 / 3])
def test_the_wheel_is_a_thin_disc_of_exactly_its_axial_inertia(wheel_inertia):
    # 0.032061583077629 kg m^2 broke MuJoCo's triangle inequality when written to 9 digits.
    physics = Physics(
        P.nominal({"wheel_inertia_kgm2": wheel_inertia}), with_cart=False, with_ramp=False
    )
    inertia = physics.model.body("wheel").inertia.tolist()
    assert inertia == [wheel_inertia / 2, wheel_inertia, wheel_inertia / 2]


def test_cart_sticks_below_static_friction():
    p = P.nominal()
    xs, _, _ = _push_cart(0.95 * p["cart_static_friction_n"])
    assert abs(xs[-1] - xs[49]) < 5e-4  # < 0.5 mm in 2.5 s


def test_cart_breaks_away_above_static_friction_and_resistance_drops():
    p = P.nominal()
    force = 1.1 * p["cart_static_friction_n"]
    xs, vs, p = _push_cart(force)
    assert xs[-1] - xs[49] > 0.5
    accel = np.gradient(vs, 0.01)
    mass = p["cart_mass_kg"]
    resistance = force - mass * accel[-50:]
    expected = p["cart_kinetic_friction_n"] + p["cart_viscous_nspm"] * vs[-50:]
    assert resistance.mean() < 0.9 * p["cart_static_friction_n"]
    np.testing.assert_allclose(resistance.mean(), expected.mean(), rtol=0.05)


def test_pulse_maps_to_the_generalised_disturbance():
    """At a tilted pose, the pulse actuators' force equals MuJoCo's own force-at-a-point, and
    disturbance_nm maps it onto the paper's rows through the rolling kinematics."""
    p = P.nominal()
    physics = Physics(p, with_cart=False, with_ramp=False)
    m, d = physics.model, physics.data
    psi, force, height = 0.2, 50.0, 0.7
    d.qpos[m.joint("pitch").qposadr[0]] = psi
    mujoco.mj_forward(m, d)
    physics.set_pulses(force, height, 0.0)
    mujoco.mj_forward(m, d)
    body = m.body("robot").id
    qfrc_pulse = d.qfrc_actuator.copy()  # the motor's command is zero: the pulse actuators
    point = d.xpos[body] + height * np.array([np.sin(psi), 0.0, np.cos(psi)])
    qfrc_point = np.zeros(m.nv)
    mujoco.mj_applyFT(m, d, np.array([force, 0.0, 0.0]), np.zeros(3), point, body, qfrc_point)
    np.testing.assert_allclose(qfrc_pulse, qfrc_point, atol=1e-12)
    # Rows of Eq. 3-4 on flat ground: d_psi = Q_pitch - Q_wheel, d_theta = r_w Q_x + Q_wheel.
    qx, qp, qw = (m.joint(n).dofadr[0] for n in ("root_x", "pitch", "wheel"))
    d_psi, d_theta = physics.disturbance_nm()
    assert d_psi == pytest.approx(qfrc_point[qp] - qfrc_point[qw])
    assert d_theta == pytest.approx(p["wheel_radius_m"] * qfrc_point[qx] + qfrc_point[qw])
    assert d_psi == pytest.approx(force * height * np.cos(psi))


def _mujoco_rows(
    physics: Physics, d: mujoco.MjData, slope: float
) -> tuple[float, float, float] | None:
    """``(d_psi, d_theta, slope)`` from what MuJoCo applies in ``d``, a fresh ``mj_forward`` of
    the returned state: the tendon's part of qfrc_passive, the pulse actuators through the
    sites' Jacobians, gravity on root_z, mapped to the rows along the ground at MuJoCo's own
    contact normal; None while the wheel is off the ground (the rows assume rolling). Wedged
    in a concave corner the wheel touches two faces: the one nearest ``slope`` is taken."""
    m = physics.model
    dofs = [m.joint(n).dofadr[0] for n in ("root_x", "root_z", "pitch")]
    q = np.zeros(m.nv)
    if physics.with_cart:
        q[dofs] += d.qfrc_passive[dofs]  # no joint damping on these three dofs: the tendon
    for name in scene.PULSE_SITES:
        jacp = np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, None, m.site(name).id)
        q += jacp.T @ np.array([d.ctrl[m.actuator(name).id], 0.0, 0.0])
    weight = sum(m.body_mass[m.body(b).id] for b in ("robot", "wheel")) * GRAVITY_MPS2
    q[dofs[1]] -= weight
    wheel = m.geom("wheel").id
    normals = [
        (c.frame[:3] if c.geom2 == wheel else -c.frame[:3])
        for c in d.contact[: d.ncon]
        if wheel in (c.geom1, c.geom2)
    ]
    if not normals:
        return None
    alpha = min((math.atan2(-n[0], n[2]) for n in normals), key=lambda a: abs(a - slope))
    r_w = physics.wheel_radius_m
    return q[dofs[2]], r_w * (math.cos(alpha) * q[dofs[0]] + math.sin(alpha) * q[dofs[1]]), alpha


@pytest.mark.parametrize(
    ("env_id", "kwargs", "seed"),
    [
        ("wipcart/PushCartRamp-v1", {"params": {"ramp_length_m": 1.0}, "randomize": False}, 0),
        ("wipcart/PushCartBump-v1", {}, 4),  # bumps on the robot and on the cart
    ],
    ids=["over both fillets", "bumps"],
)
def test_tau_d_and_grip_are_what_mujoco_applies_at_the_returned_state(env_id, kwargs, seed):
    env = gym.make(env_id, **kwargs)
    physics = env.unwrapped.physics
    controller = make("lqr_dob_ff", env)
    obs, info = env.reset(seed=seed)
    slopes, worst, airborne = set(), np.zeros(2), 0
    probe = mujoco.MjData(physics.model)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(controller(obs))
        done = terminated or truncated
        probe.qpos[:], probe.qvel[:] = physics.data.qpos, physics.data.qvel
        probe.ctrl[:], probe.xfrc_applied[:] = physics.data.ctrl, physics.data.xfrc_applied
        mujoco.mj_forward(physics.model, probe)
        rows = _mujoco_rows(physics, probe, info["slope_rad"])
        if rows is None:  # the wheel hops over the ramp's top edge for a few steps
            airborne += 1
            continue
        d_psi, d_theta, alpha = rows
        worst = np.maximum(worst, np.abs(info["tau_d"] - (d_psi, d_theta)))
        slopes.add(round(alpha, 3))
        assert info["slope_rad"] == pytest.approx(alpha, abs=1e-6)
        # The grip force is the tendon's force recomputed from scratch at the returned state.
        p = physics.params
        tendon = -p["grip_stiffness_npm"] * (probe.ten_length[0] - p["grip_reach_m"])
        tendon -= p["grip_damping_nspm"] * probe.ten_velocity[0]
        assert info["grip_force_n"] == pytest.approx(tendon, abs=1e-6)
    assert np.all(worst < 0.1), worst  # N m per row
    assert airborne < 20
    if "ramp_length_m" in kwargs.get("params", {}):
        assert len(slopes) > 10  # flat, both fillets' chords, the face, the top


def _breakaway_time(control_period_s: float, physics_timestep_s: float) -> float:
    """When a cart pushed at 1.2 x its static friction first moves 1 mm (s), interpolated."""
    p = P.nominal({"physics_timestep_s": physics_timestep_s, "control_period_s": control_period_s})
    physics = Physics(p, with_cart=True, with_ramp=False)
    physics.model.tendon_stiffness[0] = physics.model.tendon_damping[0] = 0.0
    mujoco.mj_forward(physics.model, physics.data)  # a changed model: before the next step
    x0, t_prev, x_prev = _cart_motion(physics)[0], 0.0, 0.0
    while physics.time_s < 2.0:
        physics.set_pulses(0.0, 0.0, 1.2 * p["cart_static_friction_n"])
        physics.step(0.0)
        x = _cart_motion(physics)[0] - x0
        if x > 1e-3:
            return t_prev + (1e-3 - x_prev) / (x - x_prev) * (physics.time_s - t_prev)
        t_prev, x_prev = physics.time_s, x
    raise AssertionError("the cart never broke away")


# 5 ms is not a whole number of the shipped 2 ms steps: at 1 ms, and at 2 ms with 4 ms.
@pytest.mark.parametrize("fast_s, physics_s", [(0.005, 0.001), (0.004, 0.002)])
def test_cart_friction_acts_at_the_physics_rate_whatever_the_control_period(fast_s, physics_s):
    fast, slow = _breakaway_time(fast_s, physics_s), _breakaway_time(0.010, physics_s)
    assert 0.0 < fast < 1.0
    assert abs(fast - slow) < 0.002
