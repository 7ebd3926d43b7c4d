"""Calibration results shipped as data: identified disturbance directions, by robot.

The experiments that produce them need the simulator, so they run once, above
the controllers (``wipcart identify``, :mod:`wipcart.calibration.identify`),
and their results are written to ``wipcart/baselines/data/*.json``. A
controller's constructor then takes plain arrays and runs no simulation.

An entry holds for one robot: the parameters that enter its linear model and
the experiments (:data:`ROBOT_KEYS`), the control and physics periods, and the
result. :func:`lookup` refuses a robot it does not know, so a changed robot
never silently gets another robot's ``D``.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

DATA_DIR = Path(__file__).parent / "data"
IDENTIFIED_FILE = DATA_DIR / "identified.json"
# What the identification depends on: the robot alone on flat ground, its timing and
# the height of the known force.
ROBOT_KEYS: tuple[str, ...] = (
    "body_mass_kg",
    "wheel_mass_kg",
    "wheel_radius_m",
    "com_height_m",
    "body_inertia_kgm2",
    "wheel_inertia_kgm2",
    "rotor_inertia_kgm2",
    "gear_ratio",
    "wheel_damping_nms",
    "torque_limit_nm",
    "wheel_ground_friction",
    "control_period_s",
    "physics_timestep_s",
)


class NotCalibrated(ValueError):
    """No shipped calibration matches this robot; the message says how to get one."""


def robot_key(params: Mapping[str, float]) -> dict[str, float]:
    """The parameters of ``params`` an identification depends on."""
    return {k: float(params[k]) for k in ROBOT_KEYS}


@functools.cache
def _entries(path: Path) -> tuple[dict[str, Any], ...]:
    if not path.exists():
        return ()
    return tuple(json.loads(path.read_text())["entries"])


def lookup(kind: str, params: Mapping[str, float], **conditions: Any) -> np.ndarray:
    """The shipped result ``kind`` (e.g. ``"D_handforce"``) for the robot of ``params``.

    ``conditions`` must also match the entry (e.g. the experiment's force height).
    Raises :class:`NotCalibrated` if no entry matches.
    """
    key = robot_key(params)
    for entry in _entries(IDENTIFIED_FILE):
        if entry["robot"] == key and all(entry.get(k) == v for k, v in conditions.items()):
            if kind in entry:
                return np.asarray(entry[kind], dtype=float).reshape(4, 1)
    raise NotCalibrated(
        f"no shipped {kind} for this robot ({IDENTIFIED_FILE.name} holds the nominal one); "
        "identify it for yours with wipcart.calibration.identify (or `wipcart identify "
        "--param KEY=VALUE`), and pass it as disturbance_direction=..."
    )
