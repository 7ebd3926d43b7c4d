"""Physical parameters of the wipcart scene, their units, defaults and randomisation ranges.

No measured I-PENTAR parameter table is public. The defaults describe a light,
human-scale assistant robot of the I-PENTAR class (docs/environments.md,
"Parameters"); every key carries its unit as a suffix (``_kg``, ``_m``,
``_nm`` ...), and the same keys are used in ``info["params"]``.

Randomisation ranges per split
------------------------------
``train`` and ``test`` share one distribution (evaluation uses seeds disjoint
from training); ``ood`` is out of distribution: heavier carts, lower friction
and a steeper ramp. Keys that are not listed in a split keep their nominal
value.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection, Mapping
from typing import Any

import numpy as np

from wipcart.core.checks import check_choice, is_number


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One physical parameter: its default, unit, meaning and admissible interval."""

    default: float
    unit: str
    doc: str
    low: float = 0.0  # admissible interval (inclusive low, exclusive high unless equal)
    high: float = math.inf
    low_inclusive: bool = False


# Order matters only for documentation and for the CSV columns of the harness.
PARAM_SPECS: dict[str, ParamSpec] = {
    # --- robot (two-DOF wheeled inverted pendulum, docs/design.md, "The linear model") ---
    "body_mass_kg": ParamSpec(30.0, "kg", "M_g, body mass including arms"),
    "wheel_mass_kg": ParamSpec(4.0, "kg", "m_w, both wheels lumped"),
    "wheel_radius_m": ParamSpec(0.10, "m", "r_w, wheel radius"),
    "com_height_m": ParamSpec(0.40, "m", "l_g, axle to body centre of gravity"),
    "body_inertia_kgm2": ParamSpec(2.5, "kg m^2", "I_yy, body pitch inertia about its CoG"),
    "wheel_inertia_kgm2": ParamSpec(0.02, "kg m^2", "I_wa, both wheels about the axle"),
    "rotor_inertia_kgm2": ParamSpec(
        2.6e-5,
        "kg m^2",
        "I_ra, rotors of both motors; reflected as gear^2 I_ra (joint armature)",
        low_inclusive=True,
    ),
    "gear_ratio": ParamSpec(40.0, "-", "gamma, motor reduction ratio", low=1.0, low_inclusive=True),
    "wheel_damping_nms": ParamSpec(
        0.5, "N m s/rad", "c_w, viscous damping between body and wheel", low_inclusive=True
    ),
    "torque_limit_nm": ParamSpec(30.0, "N m", "tau_max, total wheel torque limit"),
    "wheel_ground_friction": ParamSpec(1.5, "-", "Coulomb coefficient, wheel tyre on ground"),
    # --- ground ---
    "ramp_slope_deg": ParamSpec(
        10.0, "deg", "alpha, ramp slope (uphill positive)", low=0.0, high=90.0, low_inclusive=True
    ),
    "ramp_start_m": ParamSpec(
        1.2,
        "m",
        "horizontal distance from the robot's start to the foot of the ramp",
        low=-math.inf,
    ),
    "ramp_length_m": ParamSpec(6.0, "m", "ramp length along the slope; a flat top follows"),
    # --- cart ---
    "cart_mass_kg": ParamSpec(10.0, "kg", "total cart mass, its two wheels (2 % each) included"),
    "cart_static_friction_n": ParamSpec(
        12.0, "N", "breakaway (static) friction force of the cart", low_inclusive=True
    ),
    "cart_kinetic_friction_n": ParamSpec(
        7.0, "N", "sliding (kinetic) friction force of the cart, <= static", low_inclusive=True
    ),
    "cart_viscous_nspm": ParamSpec(
        3.0, "N s/m", "viscous/rolling drag of the cart", low_inclusive=True
    ),
    "cart_stribeck_velocity_mps": ParamSpec(
        0.05, "m/s", "speed over which friction falls from static to kinetic"
    ),
    # --- grip (arms modelled as a stiff spring-damper along hand -> handle) ---
    "grip_height_m": ParamSpec(0.60, "m", "h, handle height above the axle"),
    "grip_reach_m": ParamSpec(0.40, "m", "hand-to-handle rest distance (arm length)"),
    "grip_stiffness_npm": ParamSpec(1.0e4, "N/m", "arm stiffness along hand -> handle"),
    "grip_damping_nspm": ParamSpec(
        300.0, "N s/m", "arm damping along hand -> handle", low_inclusive=True
    ),
    "grip_force_limit_n": ParamSpec(250.0, "N", "grip force beyond which the hand loses the cart"),
    "grip_slip_time_s": ParamSpec(
        0.0,
        "s",
        "how long the grip force must stay beyond the limit for the hand to lose the cart "
        "(0: one control sample beyond it; the -v2 ids default to 0.03)",
        low_inclusive=True,
    ),
    # --- ObserverTest's known force (Fig. 5): horizontal, on the body axis ---
    "test_force_n": ParamSpec(20.0, "N", "known horizontal force, +x forward", low=-math.inf),
    "test_force_height_m": ParamSpec(0.6, "m", "height of the known force above the axle"),
    "test_force_start_s": ParamSpec(2.0, "s", "time the known force steps on", low_inclusive=True),
    # --- timing ---
    "control_period_s": ParamSpec(0.01, "s", "env step (one action held this long)"),
    "physics_timestep_s": ParamSpec(0.002, "s", "MuJoCo integration step"),
}

# Keys that change the env's dt; pinning them per episode would change the
# meaning of max_episode_steps, so only the constructor may set them.
TIMING_KEYS = ("control_period_s", "physics_timestep_s")

# Uniform randomisation ranges per split: {key: (low, high)}. The kinetic
# friction is sampled as a fraction of the static one so that static >=
# kinetic always holds; the fraction range is stored under a pseudo key.
KINETIC_FRACTION_KEY = "cart_kinetic_fraction"
SPLITS: dict[str, dict[str, tuple[float, float]]] = {
    "train": {
        "cart_mass_kg": (5.0, 15.0),
        "cart_static_friction_n": (6.0, 20.0),
        KINETIC_FRACTION_KEY: (0.4, 0.8),
        "cart_viscous_nspm": (1.0, 6.0),
        "test_force_n": (-40.0, 40.0),
    },
    "ood": {
        "cart_mass_kg": (15.0, 22.0),
        "cart_static_friction_n": (2.0, 6.0),
        KINETIC_FRACTION_KEY: (0.2, 0.5),
        "cart_viscous_nspm": (0.5, 2.0),
        "ramp_slope_deg": (11.0, 13.0),
        "test_force_n": (40.0, 60.0),
    },
}
SPLITS["test"] = dict(SPLITS["train"])
SPLIT_NAMES: tuple[str, ...] = ("train", "test", "ood")


def check_split(split: str, error: type[Exception] = ValueError) -> str:
    """Return ``split`` if it is one of :data:`SPLIT_NAMES`; else raise ``error``."""
    return check_choice(split, SPLIT_NAMES, "split", error)


def split_ranges(split: str) -> dict[str, tuple[float, float]]:
    """Return the randomisation ranges of ``split`` with ``cart_kinetic_friction_n`` resolved.

    The kinetic friction range is reported in newtons (static range times the
    fraction range) so that users can check samples against it.
    """
    ranges = dict(SPLITS[check_split(split)])
    f_lo, f_hi = ranges.pop(KINETIC_FRACTION_KEY)
    s_lo, s_hi = ranges["cart_static_friction_n"]
    ranges["cart_kinetic_friction_n"] = (s_lo * f_lo, s_hi * f_hi)
    return ranges


def drawn_keys(split: str, keys: Collection[str]) -> frozenset[str]:
    """The parameters among ``keys`` that ``split`` draws anew at every reset."""
    return frozenset(split_ranges(split)) & frozenset(keys)


def check_overrides(
    overrides: Collection[str],
    split: str,
    keys: Collection[str],
    pinned: Mapping[str, float] | None,
) -> None:
    """Refuse constructor ``overrides`` that ``split`` would silently draw over at every
    reset (``keys``: what the scenario randomises), unless the episode ``pinned`` them."""
    lost = sorted((drawn_keys(split, keys) & set(overrides)) - set(pinned or ()))
    if lost:
        raise ValueError(
            f"params sets {lost}, which split {split!r} draws anew at every reset; leave them "
            "out of params and pin them per episode with reset(options={'params': {...}}), "
            "or pass randomize=False to keep the nominal values"
        )


def check_mapping(values: Any, what: str) -> Mapping[str, float] | None:
    """Return parameter overrides ``values`` if they are None or a mapping, else raise
    ``ValueError``."""
    if values is not None and not isinstance(values, Mapping):
        raise ValueError(
            f"{what} must map parameter names to values, e.g. {{'ramp_slope_deg': 5.0}}, "
            f"got {values!r}"
        )
    return values


def _floats(values: Mapping[str, float], what: str) -> dict[str, float]:
    """``values`` as floats, refused (``ValueError``) if a key is not a parameter or a value
    is not a number (a bool or a string is none)."""
    check_keys(values, what)
    for key, value in values.items():
        if not is_number(value):
            raise ValueError(
                f"{what} {key} must be a number in {PARAM_SPECS[key].unit}, got {value!r}"
            )
    return {k: float(v) for k, v in values.items()}


def check_keys(keys: Any, what: str) -> None:
    """Raise ``ValueError`` naming the valid keys if any of ``keys`` is not a parameter."""
    for key in sorted(set(keys) - set(PARAM_SPECS)):
        check_choice(
            key, PARAM_SPECS, what, hint=" (see wipcart.envs.params.PARAM_SPECS for units)"
        )


def validate(params: Mapping[str, float]) -> None:
    """Raise ``ValueError`` for a parameter set that is physically impossible.

    Checks each value against its admissible interval and the couplings between
    values (kinetic <= static friction, physics step divides the control period).
    """
    check_keys(params, "parameter")
    for key, value in params.items():
        spec = PARAM_SPECS[key]
        if not math.isfinite(value):
            raise ValueError(f"parameter {key} must be finite, got {value!r}")
        below = value < spec.low or (value == spec.low and not spec.low_inclusive)
        if below or value >= spec.high:
            lo = "[" if spec.low_inclusive else "("
            raise ValueError(
                f"parameter {key}={value!r} {spec.unit} is impossible; it must lie in "
                f"{lo}{spec.low}, {spec.high}) ({spec.doc})"
            )
    if params["cart_kinetic_friction_n"] > params["cart_static_friction_n"]:
        raise ValueError(
            "cart_kinetic_friction_n must not exceed cart_static_friction_n "
            f"(got {params['cart_kinetic_friction_n']} N > {params['cart_static_friction_n']} N); "
            "a cart that slides harder than it sticks has no breakaway"
        )
    ratio = params["control_period_s"] / params["physics_timestep_s"]
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ValueError(
            f"control_period_s ({params['control_period_s']}) must be a whole multiple of "
            f"physics_timestep_s ({params['physics_timestep_s']})"
        )


def nominal(overrides: Mapping[str, float] | None = None) -> dict[str, float]:
    """Return the default parameter set with ``overrides`` applied and validated."""
    params = {key: spec.default for key, spec in PARAM_SPECS.items()}
    if overrides:
        params.update(_floats(overrides, "parameter"))
    validate(params)
    return params


def sample(
    rng: np.random.Generator,
    base: Mapping[str, float],
    split: str,
    keys: Collection[str],
    pinned: Mapping[str, float] | None = None,
) -> dict[str, float]:
    """Draw one episode's parameters: the ``keys`` that ``split`` randomises, around ``base``.

    ``pinned`` values win over both. The same random draws are made whatever is
    pinned, so pinning one parameter does not shift the samples of the others.
    """
    check_split(split)
    wanted = set(keys)
    if "cart_kinetic_friction_n" in wanted:
        wanted.add(KINETIC_FRACTION_KEY)
    params = dict(base)
    draws = {
        key: float(rng.uniform(lo, hi)) for key, (lo, hi) in SPLITS[split].items() if key in wanted
    }
    fraction = draws.pop(KINETIC_FRACTION_KEY, None)
    params.update(draws)
    if fraction is not None:
        params["cart_kinetic_friction_n"] = fraction * params["cart_static_friction_n"]
    if pinned:
        floats = _floats(pinned, "pinned parameter")
        timing = sorted(set(pinned) & set(TIMING_KEYS))
        if timing:
            raise ValueError(
                f"{timing} cannot be pinned per episode because they set the env's dt; "
                "pass them to the constructor instead: gym.make(id, params={...})"
            )
        params.update(floats)
        if (
            fraction is not None
            and "cart_static_friction_n" in pinned
            and ("cart_kinetic_friction_n" not in pinned)
        ):
            params["cart_kinetic_friction_n"] = fraction * params["cart_static_friction_n"]
    validate(params)
    return params
