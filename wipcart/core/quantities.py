"""Gravity and the quantities derived from the robot's parameters, computed in one place.

Parameters are keyed as in :mod:`wipcart.envs.params` (units in the keys). The
physics layer (MJCF armature, slope load) and the controllers' linear model both
read these, so the two can never disagree about, say, the reflected rotor inertia.
"""

from __future__ import annotations

from collections.abc import Mapping

GRAVITY_MPS2 = 9.81


def reflected_rotor_inertia_kgm2(params: Mapping[str, float]) -> float:
    """``gamma^2 I_ra`` (kg m^2): the rotors' inertia seen at the wheel through the gear."""
    return params["gear_ratio"] ** 2 * params["rotor_inertia_kgm2"]


def robot_mass_kg(params: Mapping[str, float]) -> float:
    """``M_g + m_w`` (kg): the mass a slope pulls back along the path."""
    return params["body_mass_kg"] + params["wheel_mass_kg"]


def robot_weight_n(params: Mapping[str, float]) -> float:
    """``(M_g + m_w) g`` (N)."""
    return robot_mass_kg(params) * GRAVITY_MPS2


def gravity_torque_nm_per_rad(params: Mapping[str, float]) -> float:
    """``M_g g l_g`` (N m/rad): the body's toppling stiffness about the axle."""
    return params["body_mass_kg"] * GRAVITY_MPS2 * params["com_height_m"]
