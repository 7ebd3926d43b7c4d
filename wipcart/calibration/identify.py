"""The paper's identification of ``D`` "through experimentation", run in the simulator.

``wipcart identify`` runs these experiments for the nominal robot (or one given
with ``--param``) and prints the entry that :mod:`wipcart.baselines.calibrated`
ships in ``wipcart/baselines/data/identified.json`` (``--write`` updates it).

Hand-force experiment (``D_handforce``): the robot stands on flat ground under
LQR; a horizontal force steps on at height ``h`` on the body axis; the fit of
:func:`wipcart.baselines.identification.fit_pooled` gives ``D``.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from wipcart.baselines import calibrated
from wipcart.baselines.identification import fit_pooled
from wipcart.baselines.linear_model import LinearModel
from wipcart.baselines.lqr import lqr_gains
from wipcart.core.files import write_text_atomic
from wipcart.envs.physics import Physics

IDENTIFICATION_FORCES_N: tuple[float, ...] = (-30.0, -15.0, 15.0, 30.0)
QUIET_S = 1.0  # standing still before each force steps on
FORCE_S = 6.0  # how long each force acts


def standing_record(
    params: Mapping[str, float], force_n: float, height_m: float, gains: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(states, torques, tau_d)`` of the robot standing under LQR while ``force_n`` (N) acts
    ``height_m`` above the axle after :data:`QUIET_S`; ``tau_d = F h`` (N m) per period."""
    physics = Physics(params, with_cart=False, with_ramp=False)
    dt = physics.control_period_s
    n_quiet = round(QUIET_S / dt)
    n_total = n_quiet + round(FORCE_S / dt)
    x = np.array(physics.robot_state())
    states, torques, known = [x], [], []
    for k in range(n_total):
        applied = force_n if k >= n_quiet else 0.0
        physics.set_pulses(applied, height_m, 0.0)
        tau = float(np.clip(gains @ x, -physics.torque_limit_nm, physics.torque_limit_nm))
        physics.step(tau)
        x = np.array(physics.robot_state())
        states.append(x)
        torques.append(tau)
        known.append(applied * height_m)
    return np.array(states), np.array(torques), np.array(known)


@functools.lru_cache(maxsize=32)
def _handforce(key: tuple[tuple[str, float], ...], height_m: float) -> np.ndarray:
    params = dict(key)
    model = LinearModel.from_params(params)
    gains = lqr_gains(model)
    records = [standing_record(params, f, height_m, gains) for f in IDENTIFICATION_FORCES_N]
    return fit_pooled(records, model, params["control_period_s"])


def handforce_direction(params: Mapping[str, float], height_m: float) -> np.ndarray:
    """``D`` (4 x 1) fitted to the acceleration signature of a hand force at ``height_m``."""
    return _handforce(tuple(sorted(params.items())), float(height_m)).copy()


def identify(params: Mapping[str, float]) -> dict[str, Any]:
    """Run every identification experiment for the robot of ``params``; the data entry."""
    height = params["test_force_height_m"]
    return {
        "robot": calibrated.robot_key(params),
        "height_m": height,
        "D_handforce": handforce_direction(params, height).ravel().tolist(),
        "command": "wipcart identify",
    }


def write_entry(entry: dict[str, Any]) -> None:
    """Store ``entry`` in the shipped data file, replacing one for the same robot."""
    path = calibrated.IDENTIFIED_FILE
    data = json.loads(path.read_text())
    data["entries"] = [e for e in data["entries"] if e["robot"] != entry["robot"]] + [entry]
    write_text_atomic(path, json.dumps(data, indent=2) + "\n")
