"""The MuJoCo model of the wipcart scene, written as MJCF from a parameter set.

This module owns the physics: every number in the scene comes from the
parameter dict of :mod:`wipcart.envs.params`, and the env derives its time
step, torque limit and spaces from the compiled model.

Scene (sagittal plane, x forward/uphill, z up, pitch about +y)
--------------------------------------------------------------
- ``robot``: planar root (``root_x``, ``root_z`` slides, ``pitch`` hinge) at the
  axle, body mass ``M_g`` with its CoG ``l_g`` above the axle. Positive pitch
  leans forward.
- ``wheel``: child of ``robot`` on the hinge ``wheel`` (angle relative to the
  body). The wheel rolls on the ground by contact (a sphere collider; the
  robot is planar, so a sphere and a cylinder touch the ground alike). The
  motor acts on this joint, so its torque acts +tau on the wheel and -tau on
  the body; the rotor's reflected inertia gear^2 I_ra is the joint
  ``armature`` and the body-wheel viscous friction its ``damping``.
- Ground: a plane, a ramp box of slope alpha starting at ``ramp_start_m`` and a
  flat top box after ``ramp_length_m``.
- ``cart`` (optional): planar chassis on two wheels. Its resistance is load
  independent, as the parameter names in newtons say: the static part is the
  wheels' joint ``frictionloss`` (a true stick constraint), the viscous part
  their ``damping``; the drop from static to kinetic friction once the cart
  rolls is an actuator on the chassis with a velocity bias clamped by its force range
  (a piecewise-linear Stribeck curve: the resistance falls linearly from static to
  kinetic over the first ``cart_stribeck_velocity_mps`` of speed). MuJoCo applies
  it every physics step, so the cart's motion does not depend on the control
  period. The cart's parameters (:data:`CART_KEYS`) are written into the compiled
  model (:func:`set_cart`): a new cart costs no recompilation.
- ``grip``: a spatial tendon from the robot's ``hand`` (on the body axis,
  ``grip_height_m`` above the axle) to the cart's ``handle``, with the arms'
  stiffness and damping and the arm length as rest length. It pushes and
  pulls; its force is the grip force.
- Pulses on the robot (bumps, the known test force) are horizontal world-frame
  forces at a point of the body axis, applied by two site actuators
  (:data:`PULSE_SITES`); pulses on the cart act at its centre of mass.
- ``imu`` (``-v2``'s sensing): a site on the body axis with MuJoCo's ``gyro`` and the
  site's ``framelinvel`` (:mod:`wipcart.envs.sensing`).

The integrator is ``implicitfast`` for ``-v1`` and ``Euler`` from ``-v2``: MuJoCo 4.2
changed how implicitfast integrates the grip tendon's damper, which joins two kinematic
trees, and with it every ``-v1`` figure; Euler gives the same episodes on 4.1 and 4.2 and
converges at 2 ms (docs/physics.md).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping

import mujoco

from wipcart.core.quantities import reflected_rotor_inertia_kgm2
from wipcart.envs import sensing
from wipcart.envs.geometry import (
    CART_COG_HEIGHT_M,
    CART_HANDLE_TO_AXLE_M,
    CART_LENGTH_M,
    CART_WHEEL_MASS_FRACTION,
    CART_WHEEL_RADIUS_M,
    ground_polyline,
)
from wipcart.envs.params import PARAM_SPECS

# Parameters that are not in the compiled model: they act from Python (grip limit,
# the test force) or set the env's control period.
NON_MODEL_KEYS = frozenset(
    {
        "grip_force_limit_n",
        "grip_slip_time_s",
        "test_force_n",
        "test_force_height_m",
        "test_force_start_s",
        "control_period_s",
    }
)
# The cart's parameters: set_cart writes them into a compiled model. Models are compiled
# with the default cart and then set, so that a model's solver statistics (computed
# once, at compile time) never depend on which cart it was compiled for.
CART_KEYS = (
    "cart_mass_kg",
    "cart_static_friction_n",
    "cart_kinetic_friction_n",
    "cart_viscous_nspm",
    "cart_stribeck_velocity_mps",
)
CART_WHEELS = ("cart_wheel_rear", "cart_wheel_front")
HAND_NAME = "hand"
HANDLE_NAME = "handle"
WORLD_SITE = "world"
# A horizontal force F at height h on the body axis is F (1 - h/S) at the axle plus F h/S
# at height S: the same force and moment for every pitch. Two world-frame site actuators
# apply it, so MuJoCo turns its moment with the body at every physics step.
PULSE_SITES = ("pulse_axle", "pulse_top")
PULSE_SPAN_M = 1.0


SOLREF_S = 0.004  # contact and friction time constant (s); at least 2 physics steps


def solref_s(params: Mapping[str, float]) -> float:
    """The constraints' time constant: :data:`SOLREF_S`, or two physics steps if longer
    (MuJoCo's stability limit)."""
    return max(SOLREF_S, 2 * params["physics_timestep_s"])


def _f(*values: float) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def scene_xml(
    params: Mapping[str, float],
    *,
    with_cart: bool,
    with_ramp: bool = True,
    integrator: str = "implicitfast",
    imu: bool = False,
) -> str:
    """Return the MJCF text of the scene for ``params`` (see the module docstring).

    ``integrator`` is MuJoCo's (``-v1``: ``"implicitfast"``, ``-v2``: ``"Euler"``);
    ``imu`` adds the IMU's site and its sensors (:mod:`wipcart.envs.sensing`), which only
    a model that senses needs.
    """
    p = params
    r_w = p["wheel_radius_m"]
    h = p["grip_height_m"]
    l_g = p["com_height_m"]
    i_yy = p["body_inertia_kgm2"]
    i_wa = p["wheel_inertia_kgm2"]
    # A thin disc's transverse inertias are half its axial one, which sits exactly on
    # MuJoCo's triangle inequality (A + B >= C); 9 rounded digits could break it, so these
    # are written in full (the same text for the default 0.02 kg m^2).
    wheel_diag = f"{i_wa / 2!r} {i_wa!r} {i_wa / 2!r}"
    armature = reflected_rotor_inertia_kgm2(p)
    tau_max = p["torque_limit_nm"]
    mu = p["wheel_ground_friction"]
    top = max(l_g * 2.0, h + 0.15)  # drawn height of the torso above the axle

    ramp_geoms = ""
    if with_ramp and p["ramp_slope_deg"] > 0:
        thick = 0.2
        pts = ground_polyline(p)
        for i, (a, b) in enumerate(itertools.pairwise(pts)):
            # A box whose top face is the segment a -> b.
            dx, dz = b[0] - a[0], b[1] - a[1]
            seg = math.hypot(dx, dz)
            ang = math.atan2(dz, dx)
            cx = 0.5 * (a[0] + b[0]) + 0.5 * thick * math.sin(ang)
            cz = 0.5 * (a[1] + b[1]) - 0.5 * thick * math.cos(ang)
            quat = _f(math.cos(-ang / 2), 0.0, math.sin(-ang / 2), 0.0)
            ramp_geoms += f"""
    <geom name="ramp{i}" type="box" size="{_f(seg / 2, 0.5, thick / 2)}" pos="{_f(cx, 0, cz)}" quat="{quat}" material="ramp" conaffinity="1"/>"""

    cart = ""
    tendon = ""
    drops = ""
    if with_cart:
        r_c = CART_WHEEL_RADIUS_M
        c = cart_fields(p)
        m_chassis, i_chassis = c["chassis_mass_kg"], c["chassis_inertia_kgm2"]
        m_cw, i_cw = c["wheel_mass_kg"], c["wheel_inertia_kgm2"]
        frictionloss, damping = c["frictionloss_nm"], c["damping_nms"]
        drops = f"""
    <general name="cart_drop" joint="cart_x" gainprm="0" biastype="affine" biasprm="0 0 {c["drop_gain_nspm"]:.9g}" forcelimited="true" forcerange="{_f(-c["drop_force_n"], c["drop_force_n"])}"/>"""
        x_handle = p["grip_reach_m"]
        x_rear = x_handle + CART_HANDLE_TO_AXLE_M
        x_mid = x_rear + CART_LENGTH_M / 2
        handle_z = r_w + h - r_c  # in the cart frame (origin at axle height)
        cart = f"""
    <body name="cart" pos="{_f(x_mid, 0, r_c)}">
      <joint name="cart_x" type="slide" axis="1 0 0"/>
      <joint name="cart_z" type="slide" axis="0 0 1"/>
      <joint name="cart_pitch" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 {CART_COG_HEIGHT_M}" mass="{m_chassis:.9g}"
                diaginertia="{_f(i_chassis, i_chassis, i_chassis)}"/>
      <geom name="cart_deck" type="box" size="{_f(CART_LENGTH_M / 2 + 0.04, 0.25, 0.02)}"
            pos="0 0 0.06" material="cart" contype="0" conaffinity="0" mass="0"/>
      <geom name="cart_load" type="box" size="{_f(CART_LENGTH_M / 2, 0.22, 0.12)}"
            pos="0 0 0.2" material="load" contype="0" conaffinity="0" mass="0"/>
      <geom name="cart_post" type="capsule" fromto="{_f(-CART_LENGTH_M / 2 - 0.04, 0, 0.06, -CART_LENGTH_M / 2 - 0.08, 0, handle_z)}"
            size="0.015" material="cart" contype="0" conaffinity="0" mass="0"/>
      <site name="{HANDLE_NAME}" pos="{_f(x_handle - x_mid, 0, handle_z)}" size="0.025" rgba="0.9 0.2 0.2 1"/>
      <body name="cart_wheel_rear" pos="{_f(-CART_LENGTH_M / 2, 0, 0)}">
        <joint name="cart_wheel_rear" class="cart_wheel" frictionloss="{frictionloss:.9g}" damping="{damping:.9g}"/>
        <inertial pos="0 0 0" mass="{m_cw:.9g}" diaginertia="{_f(i_cw, i_cw, i_cw)}"/>
        <geom name="cart_wheel_rear" type="sphere" size="{r_c}" friction="{mu} 0.005 0.0001" material="tyre" mass="0" contype="1"/>
      </body>
      <body name="cart_wheel_front" pos="{_f(CART_LENGTH_M / 2, 0, 0)}">
        <joint name="cart_wheel_front" class="cart_wheel" frictionloss="{frictionloss:.9g}" damping="{damping:.9g}"/>
        <inertial pos="0 0 0" mass="{m_cw:.9g}" diaginertia="{_f(i_cw, i_cw, i_cw)}"/>
        <geom name="cart_wheel_front" type="sphere" size="{r_c}" friction="{mu} 0.005 0.0001" material="tyre" mass="0" contype="1"/>
      </body>
    </body>"""
        tendon = f"""
  <tendon>
    <spatial name="grip" stiffness="{p["grip_stiffness_npm"]:.9g}" damping="{p["grip_damping_nspm"]:.9g}"
             springlength="{p["grip_reach_m"]:.9g}" width="0.02" rgba="0.3 0.3 0.35 1">
      <site site="{HAND_NAME}"/>
      <site site="{HANDLE_NAME}"/>
    </spatial>
  </tendon>"""

    imu_site, imu_sensors = _imu_xml() if imu else ("", "")
    return f"""<mujoco model="wipcart">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="{p["physics_timestep_s"]:.9g}" integrator="{integrator}" cone="elliptic"
          impratio="10" noslip_iterations="3"/>
  <visual>
    <global offwidth="1280" offheight="720"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/>
  </visual>
  <asset>
    <!-- Small procedural textures: at 256 px they took 6 of the 8 ms a compile costs. -->
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.95 0.97 1"
             width="32" height="32"/>
    <texture name="grid" type="2d" builtin="checker" width="64" height="64"
             rgb1="0.82 0.84 0.86" rgb2="0.72 0.74 0.77"/>
    <material name="ground" texture="grid" texrepeat="8 8" texuniform="true"/>
    <material name="ramp" rgba="0.62 0.55 0.45 1"/>
    <material name="body" rgba="0.25 0.45 0.75 1"/>
    <material name="tyre" rgba="0.1 0.1 0.1 1"/>
    <material name="hub" rgba="0.8 0.8 0.8 1"/>
    <material name="cart" rgba="0.45 0.45 0.5 1"/>
    <material name="load" rgba="0.85 0.65 0.3 1"/>
  </asset>
  <default>
    <!-- Stiff contacts: with MuJoCo's default solref (0.02 s) the tyre creeps and the
         linearised dynamics differ from the rigid-rolling model by 5-7 %. -->
    <geom contype="0" conaffinity="0" condim="3" solref="{_f(solref_s(p), 1)}"
          solimp="0.99 0.999 0.001"/>
    <default class="cart_wheel">
      <joint type="hinge" axis="0 1 0" solreffriction="{_f(solref_s(p), 1)}"
             solimpfriction="0.99 0.999 0.001"/>
    </default>
  </default>
  <worldbody>
    <light name="sun" pos="0 -3 6" dir="0 0.4 -1" directional="true"/>
    <site name="{WORLD_SITE}" pos="0 0 0" size="0.001" rgba="0 0 0 0"/>
    <geom name="ground" type="plane" size="60 2 0.1" material="ground" contype="0" conaffinity="1"/>{ramp_geoms}
    <body name="robot" pos="{_f(0, 0, r_w)}">
      <camera name="side" mode="track" pos="{_f(0.9, -4.0, 1.2)}" xyaxes="1 0 0 0 0.2 1"/>
      <joint name="root_x" type="slide" axis="1 0 0"/>
      <joint name="root_z" type="slide" axis="0 0 1"/>
      <joint name="pitch" type="hinge" axis="0 1 0"/>
      <inertial pos="{_f(0, 0, l_g)}" mass="{p["body_mass_kg"]:.9g}" diaginertia="{_f(i_yy, i_yy, i_yy)}"/>
      <geom name="torso" type="capsule" fromto="{_f(0, 0, r_w * 0.6, 0, 0, top)}" size="0.07" material="body"/>
      <geom name="head" type="sphere" pos="{_f(0, 0, top + 0.1)}" size="0.09" material="body"/>
      <geom name="arm" type="capsule" fromto="{_f(0, 0, h + 0.12, 0, 0, h)}" size="0.03" material="body"/>
      <site name="{HAND_NAME}" pos="{_f(0, 0, h)}" size="0.03" rgba="0.9 0.2 0.2 1"/>
      <site name="{PULSE_SITES[0]}" pos="0 0 0" size="0.001" rgba="0 0 0 0"/>
      <site name="{PULSE_SITES[1]}" pos="{_f(0, 0, PULSE_SPAN_M)}" size="0.001" rgba="0 0 0 0"/>
      <site name="com" pos="{_f(0, 0, l_g)}" size="0.02" rgba="1 1 0 1"/>{imu_site}
      <body name="wheel" pos="0 0 0">
        <joint name="wheel" type="hinge" axis="0 1 0" armature="{armature:.9g}"
               damping="{p["wheel_damping_nms"]:.9g}"/>
        <inertial pos="0 0 0" mass="{p["wheel_mass_kg"]:.9g}" diaginertia="{wheel_diag}"/>
        <geom name="wheel" type="sphere" size="{r_w:.9g}" friction="{mu} 0.005 0.0001"
              contype="1" conaffinity="0" rgba="0 0 0 0"/>
        <geom name="tyre" type="cylinder" size="{_f(r_w, 0.03)}" quat="0.7071068 0.7071068 0 0" material="tyre"/>
        <geom name="spoke" type="box" size="{_f(r_w * 0.85, 0.032, 0.012)}" material="hub"/>
      </body>
    </body>{cart}
  </worldbody>{tendon}
  <actuator>
    <motor name="wheel_motor" joint="wheel" gear="1" ctrlrange="{_f(-tau_max, tau_max)}"/>{drops}
    <general name="{PULSE_SITES[0]}" site="{PULSE_SITES[0]}" refsite="{WORLD_SITE}" gear="1 0 0 0 0 0"/>
    <general name="{PULSE_SITES[1]}" site="{PULSE_SITES[1]}" refsite="{WORLD_SITE}" gear="1 0 0 0 0 0"/>
  </actuator>{imu_sensors}
</mujoco>
"""


def _imu_xml(datasheet: sensing.ImuDatasheet = sensing.MPU6050) -> tuple[str, str]:
    """The IMU's site on the body and its sensors: the gyro, its white noise per sample as
    ``noise`` (metadata to MuJoCo) and its full scale as ``cutoff`` (MuJoCo clips the
    reading there, as the chip does), and the site's velocity, from which
    :class:`~wipcart.envs.sensing.ImuEstimator` forms the accelerometer's reading."""
    d = datasheet
    site = f"""
      <site name="{sensing.IMU_SITE}" pos="{_f(0, 0, sensing.IMU_HEIGHT_M)}" size="0.02" rgba="0.2 0.8 0.2 1"/>"""
    sensors = f"""
  <sensor>
    <gyro name="{sensing.GYRO_SENSOR}" site="{sensing.IMU_SITE}" noise="{d.gyro_noise_radps:.9g}" cutoff="{d.gyro_range_radps:.9g}"/>
    <framelinvel name="{sensing.VELOCITY_SENSOR}" objtype="site" objname="{sensing.IMU_SITE}"/>
  </sensor>"""
    return site, sensors


def cart_fields(params: Mapping[str, float]) -> dict[str, float]:
    """The compiled model's cart quantities for ``params`` (the MJCF's number format).

    The static friction and the drag act per wheel, as torques at the wheel joint: the
    force in newtons times the wheel radius, shared between the two wheels. The drop from
    static to kinetic friction acts on the chassis (it rolls at the wheels' speed): a
    force along the motion that grows with the speed and saturates at static minus
    kinetic at the Stribeck speed. On the chassis, not the light wheels, its positive
    feedback stays far inside what the implicit integrator damps at a 2 ms step.
    """
    r_c = CART_WHEEL_RADIUS_M
    m_c = params["cart_mass_kg"]
    m_cw = CART_WHEEL_MASS_FRACTION * m_c
    m_chassis = m_c - 2 * m_cw
    drop = params["cart_static_friction_n"] - params["cart_kinetic_friction_n"]
    values = {
        "chassis_mass_kg": m_chassis,
        "chassis_inertia_kgm2": m_chassis * (CART_LENGTH_M**2 + 0.3**2) / 12.0,
        "wheel_mass_kg": m_cw,
        "wheel_inertia_kgm2": 0.5 * m_cw * r_c**2,
        "frictionloss_nm": 0.5 * params["cart_static_friction_n"] * r_c,
        "damping_nms": 0.5 * params["cart_viscous_nspm"] * r_c**2,
        "drop_force_n": drop,
        "drop_gain_nspm": drop / params["cart_stribeck_velocity_mps"],
        # The wheel's share of the cart when it rolls (see set_cart).
        "rolling_inertia_kgm2": 0.5 * m_c * r_c**2,
    }
    return {k: float(f"{v:.9g}") for k, v in values.items()}


def set_cart(model: mujoco.MjModel, params: Mapping[str, float], data: mujoco.MjData) -> None:
    """Write the cart of ``params`` (:data:`CART_KEYS`) into a compiled model with a cart.

    ``data`` (of ``model``) is MuJoCo's workspace for the derived constants: its state is
    overwritten, the constants do not depend on it, and reusing one spares the allocation
    of a new one (most of a reset's cost).
    """
    c = cart_fields(params)
    chassis = model.body("cart").id
    model.body_mass[chassis] = c["chassis_mass_kg"]
    model.body_inertia[chassis] = c["chassis_inertia_kgm2"]
    for name in CART_WHEELS:
        body = model.body(name).id
        model.body_mass[body] = c["wheel_mass_kg"]
        model.body_inertia[body] = c["wheel_inertia_kgm2"]
        dof = model.joint(name).dofadr[0]
        model.dof_frictionloss[dof] = c["frictionloss_nm"]
        model.dof_damping[dof] = c["damping_nms"]
    act = model.actuator("cart_drop").id
    model.actuator_biasprm[act, 2] = c["drop_gain_nspm"]
    model.actuator_forcerange[act] = (-c["drop_force_n"], c["drop_force_n"])
    # Masses enter the constants MuJoCo derives at qpos0 (subtree masses, invweights).
    mujoco.mj_setConst(model, data)
    # MuJoCo scales a constraint's softness by the inverse inertia it computes at qpos0
    # without contacts, where a cart wheel spins freely (4000 1/(kg m^2)). Rolling, the
    # wheel carries half the cart: with that inertia the wheels' frictionloss holds a
    # sub-breakaway push (creep < 0.1 mm/s instead of 30 mm/s).
    for name in CART_WHEELS:
        model.dof_invweight0[model.joint(name).dofadr[0]] = 1.0 / c["rolling_inertia_kgm2"]


def build_model(
    params: Mapping[str, float],
    *,
    with_cart: bool,
    with_ramp: bool = True,
    integrator: str = "implicitfast",
    imu: bool = False,
) -> mujoco.MjModel:
    """Compile the scene for ``params`` (see :func:`scene_xml`), the cart set afterwards."""
    reference = {**params, **{k: PARAM_SPECS[k].default for k in CART_KEYS}}
    xml = scene_xml(
        reference, with_cart=with_cart, with_ramp=with_ramp, integrator=integrator, imu=imu
    )
    model = mujoco.MjModel.from_xml_string(xml)
    if with_cart:
        set_cart(model, params, mujoco.MjData(model))
    return model
