"""Named baselines for an env: the shipped calibration where it fits the robot, else identified.

Everything above the controllers (training, the benchmark, the reproduction)
builds baselines with :func:`controller`, so that a changed robot, or other LQR
weights, get their own ``D``, identified in the simulator, instead of an error.
"""

from __future__ import annotations

from typing import Any

from wipcart.baselines import VARIANTS, PaperController, make
from wipcart.baselines.calibrated import NotCalibrated, tuned_settings
from wipcart.calibration.identify import handforce_direction, paper_direction


def controller(name: str, env: Any, **kwargs: Any) -> PaperController:
    """The baseline ``name`` (:data:`wipcart.baselines.VARIANTS`) for ``env``'s nominal robot.

    ``lqr_dob_ff_tuned`` needs the shipped search for the env's robot: for another robot
    the error says how to run ``wipcart tune``. At another physics timestep it keeps the
    search's settings and identifies its ``D`` at that timestep
    (:func:`~wipcart.baselines.calibrated.tuned_settings`).
    """
    try:
        return make(name, env, **kwargs)
    except NotCalibrated:
        variant = VARIANTS[name]
        p = env.unwrapped.nominal_params
        if variant.tuned:  # shipped settings (or the error saying how to tune), D anew
            settings = tuned_settings(p, env.unwrapped.spec.id)
            d, _ = paper_direction(p, kwargs.get("q_diag", settings["q_diag"]))
        elif variant.direction == "handforce":
            d = handforce_direction(p, p["test_force_height_m"])
        else:
            d, _ = paper_direction(p, kwargs.get("q_diag"))
        return make(name, env, **{**kwargs, "disturbance_direction": d})


__all__ = ["VARIANTS", "controller"]
