"""Calibration results shipped as data: identified disturbance directions and tuned parameters.

The experiments and searches that produce them need the simulator, so they run
once, above the controllers (``wipcart identify`` and ``wipcart tune``,
:mod:`wipcart.calibration`), and their results live in
``wipcart/baselines/data/*.json``. A controller's constructor then takes plain
arrays and runs no simulation.

Each entry holds, for one robot, the parameters that its linear model and the
experiments depend on (:data:`ROBOT_KEYS`). A lookup refuses a robot it has no
entry for (:class:`NotCalibrated`), so a changed robot never silently gets
another robot's ``D`` or gains.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wipcart.core.files import write_text_atomic

DATA_DIR = Path(__file__).parent / "data"
IDENTIFIED_FILE = DATA_DIR / "identified.json"
TUNED_FILE = DATA_DIR / "tuned.json"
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
    "ramp_slope_deg",
    "ramp_length_m",
    "control_period_s",
    "physics_timestep_s",
)


class NotCalibrated(ValueError):
    """No shipped calibration matches this robot; the message says how to get one."""


def robot_key(params: Mapping[str, float]) -> dict[str, float]:
    """The parameters of ``params`` an identification depends on."""
    return {k: float(params[k]) for k in ROBOT_KEYS}


def same_weights(a: Sequence[float] | None, b: Sequence[float] | None) -> bool:
    """LQR weights equal up to the rounding of a JSON round trip."""
    if a is None or b is None:
        return a is b
    return bool(np.allclose(a, b, rtol=1e-9, atol=0.0))


def store(
    path: Path, entry: dict[str, Any], about: str, key: Sequence[str], sort_by: str | None = None
) -> None:
    """Write ``entry`` into the data file ``path``, replacing the entry with the same values
    of ``key``; ``about`` describes the file; ``sort_by`` orders the entries by that field
    (else the new entry goes last). The next lookup reads the new file."""
    data = json.loads(path.read_text()) if path.exists() else {"entries": []}
    data["about"] = about
    same = [entry[k] for k in key]
    kept = [e for e in data["entries"] if [e[k] for k in key] != same] + [entry]
    data["entries"] = sorted(kept, key=lambda e: e[sort_by]) if sort_by else kept
    write_text_atomic(path, json.dumps(data, indent=2) + "\n")
    entries.cache_clear()


@functools.cache
def entries(path: Path) -> tuple[dict[str, Any], ...]:
    """The entries of a shipped data file (empty if there is none)."""
    if not path.exists():
        return ()
    return tuple(json.loads(path.read_text())["entries"])


def _find(
    path: Path,
    params: Mapping[str, float],
    what: str,
    fix: str,
    *,
    robot_keys: Sequence[str] = ROBOT_KEYS,
    **match: Any,
) -> dict:
    key = robot_key(params)
    nearest: list[str] | None = None
    for entry in entries(path):
        # What keeps this entry from matching: named in the error if it is the closest.
        off = [
            f"{k}={v!r} (shipped: {entry.get(k)!r})"
            for k, v in match.items()
            if not (same_weights(entry.get(k), v) if k == "q_diag" else entry.get(k) == v)
        ]
        off += [
            f"{k}={key[k]!r} (shipped: {entry['robot'].get(k)!r})"
            for k in robot_keys
            if entry["robot"].get(k) != key[k]
        ]
        if not off:
            return entry
        nearest = off if nearest is None or len(off) < len(nearest) else nearest
    differ = f" (the closest shipped entry differs in {', '.join(nearest)})" if nearest else ""
    raise NotCalibrated(
        f"{path.name} ships no {what} for this robot and these settings{differ}; {fix}"
    )


def identified_direction(params: Mapping[str, float], q_diag: Sequence[float]) -> np.ndarray:
    """The paper's ``D`` (4 x 1), identified by experiment for this robot and LQR weights."""
    entry = _find(
        IDENTIFIED_FILE,
        params,
        "identified D",
        "wipcart.calibration.factory.controller(name, env) identifies it on the spot, or "
        "run `wipcart identify --param KEY=VALUE` and pass disturbance_direction=...",
        q_diag=[float(q) for q in q_diag],
    )
    return np.asarray(entry["D_identified"], dtype=float).reshape(4, 1)


def handforce_direction(params: Mapping[str, float], height_m: float) -> np.ndarray:
    """The ablation's ``D`` (4 x 1): fitted to a hand force's acceleration signature."""
    entry = _find(
        IDENTIFIED_FILE,
        params,
        "hand-force D",
        "identify it with wipcart.calibration.identify.handforce_direction",
        handforce_height_m=float(height_m),
    )
    return np.asarray(entry["D_handforce"], dtype=float).reshape(4, 1)


def tuned_settings(params: Mapping[str, float], env_id: str) -> dict[str, Any]:
    """``lqr_dob_ff_tuned``'s shipped parameters for ``env_id`` (from ``wipcart tune``).

    The settings (weights, observer, feedforward) are a design for the robot and its
    control period, so they hold at any physics timestep, the simulator's resolution: a
    reviewer's half-step check runs the same design. ``D`` is identified in the simulator,
    at its timestep: it is returned (``disturbance_direction``) only for the search's own
    timestep; at another one the caller identifies it anew."""
    entry = _find(
        TUNED_FILE,
        params,
        f"tuned parameters for {env_id!r}",
        f"search them with `wipcart tune --env {env_id} --param KEY=VALUE --write`",
        robot_keys=[k for k in ROBOT_KEYS if k != "physics_timestep_s"],
        env_id=env_id,
    )
    settings = {
        "q_diag": entry["q_diag"],
        "observer_settling_s": entry["observer_settling_s"],
        "reference_feedforward": entry["reference_feedforward"],
    }
    if entry["robot"]["physics_timestep_s"] == float(params["physics_timestep_s"]):
        d = np.asarray(entry["D_identified"], dtype=float).reshape(4, 1)
        settings["disturbance_direction"] = d
    return settings
