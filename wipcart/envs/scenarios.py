"""Scenario presets: what the scene holds, the reference move and the disturbances.

Each registered env id is one :class:`Scenario` of the single env class
:class:`wipcart.envs.env.WipCartEnv` (docs/environments.md). An id of your own,
registered with ``gymnasium.register`` with that class (or a subclass) as its entry point,
runs in wipcart's commands too; given as ``module:id``, ``module`` is imported first, as
``gym.make`` does. An installed package can name the module that registers its ids under
the entry-point group :data:`ENV_ENTRY_POINT_GROUP`; then the bare id works everywhere and
``wipcart envs`` lists it (docs/tutorials/add_a_scenario.md).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import math
import sys
from collections.abc import Callable, Mapping
from typing import Any

from wipcart.core.checks import check_choice
from wipcart.envs.disturbances import BumpConfig
from wipcart.envs.params import PARAM_SPECS


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One preset of :class:`~wipcart.envs.env.WipCartEnv`.

    Attributes
    ----------
    name : str
        Short name of the scenario (``push_cart_ramp``); the ids are ``wipcart/<Name>-vN``.
    with_cart : bool
        The robot grips a cart (push for a positive goal, pull for a negative one).
    with_ramp : bool
        The ground has the ramp.
    goal_m : float
        Wheel displacement the reference moves to (m); negative drives backwards.
    move_start_s, move_duration_s : float
        When the minimum-jerk reference move starts and how long it takes (s).
    episode_s : float
        Episode length (s); the registered ``max_episode_steps`` is this over the
        default control period.
    param_defaults : mapping
        Scenario-specific nominal parameters (e.g. where the ramp starts).
    bumps : BumpConfig or None
        Random bumps, or none.
    test_force : bool
        Apply the observer test's known force step to the robot body (Fig. 5).
    """

    name: str
    with_cart: bool
    with_ramp: bool
    goal_m: float
    move_start_s: float
    move_duration_s: float
    episode_s: float
    param_defaults: Mapping[str, float] = dataclasses.field(default_factory=dict)
    bumps: BumpConfig | None = None
    test_force: bool = False

    def env_id(self, version: int) -> str:
        """The registered Gymnasium id of this scenario at ``version`` (1 or 2)."""
        return f"wipcart/{_ID_NAMES[self.name]}-v{version}"

    def randomized_keys(self) -> frozenset[str]:
        """Parameter keys that this scenario's randomisation may change."""
        keys = set()
        if self.with_cart:
            keys |= {
                "cart_mass_kg",
                "cart_static_friction_n",
                "cart_kinetic_friction_n",
                "cart_viscous_nspm",
            }
        if self.with_ramp:
            keys.add("ramp_slope_deg")
        if self.test_force:
            keys.add("test_force_n")
        return frozenset(keys)


@dataclasses.dataclass(frozen=True)
class Version:
    """What an id's version fixes beside its scenario (the env's Version History).

    Attributes
    ----------
    number : int
        The ``N`` of ``-vN``.
    integrator : str
        MuJoCo's integrator, written into the model file.
    param_defaults : mapping
        Nominal parameters that differ from :data:`~wipcart.envs.params.PARAM_SPECS`'
        defaults (the scenario's own and the user's win over them).
    sensor_noise_scale : float
        Default ``sensor_noise_scale``: 0 is the true state, 1 the modelled sensors
        (:mod:`wipcart.envs.sensing`).
    action_delay_steps : int
        Default ``action_delay_steps`` (control periods of computation delay).
    """

    number: int
    integrator: str
    param_defaults: Mapping[str, float]
    sensor_noise_scale: float
    action_delay_steps: int


VERSIONS: dict[int, Version] = {
    1: Version(
        number=1,
        integrator="implicitfast",
        param_defaults={},
        sensor_noise_scale=0.0,
        action_delay_steps=0,
    ),
    # Converged physics (docs/physics.md): Euler, and a lost cart is a grip force beyond
    # the limit for 30 ms (three samples), not a damper spike of a few ms; real sensing.
    2: Version(
        number=2,
        integrator="Euler",
        param_defaults={"grip_slip_time_s": 0.03},
        sensor_noise_scale=1.0,
        action_delay_steps=1,
    ),
}


def get_version(number: int) -> Version:
    """The :class:`Version` numbered ``number``; the error lists the versions."""
    if isinstance(number, bool):  # True == 1 would pass the lookup
        raise ValueError(f"unknown version {number!r}; valid ones are {sorted(VERSIONS)}")
    return VERSIONS[check_choice(number, sorted(VERSIONS), "version")]


def min_jerk(
    t_s: float, start_s: float, duration_s: float, goal: float
) -> tuple[float, float, float]:
    """Minimum-jerk move from 0 to ``goal``: position, velocity and acceleration at ``t_s``.

    ``s(u) = 10u^3 - 15u^4 + 6u^5`` with ``u = (t - start) / duration`` clipped to [0, 1];
    units follow ``goal`` (m -> m, m/s, m/s^2).
    """
    u = (t_s - start_s) / duration_s
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return goal, 0.0, 0.0
    u2 = u * u
    pos = goal * u2 * u * (10.0 - 15.0 * u + 6.0 * u2)
    vel = goal * 30.0 * u2 * (1.0 - u) ** 2 / duration_s
    acc = goal * 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / duration_s**2
    return pos, vel, acc


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            name="observer_test",
            with_cart=False,
            with_ramp=False,
            goal_m=0.0,
            move_start_s=0.0,
            move_duration_s=1.0,
            episode_s=12.0,
            test_force=True,
        ),
        Scenario(
            name="ramp_traverse",
            with_cart=False,
            with_ramp=True,
            goal_m=2.5,
            move_start_s=1.0,
            move_duration_s=5.0,
            episode_s=16.0,
            param_defaults={"ramp_start_m": 0.5},
        ),
        Scenario(
            name="push_cart_ramp",
            with_cart=True,
            with_ramp=True,
            goal_m=2.5,
            move_start_s=1.0,
            move_duration_s=5.0,
            episode_s=16.0,
        ),
        Scenario(
            name="pull_cart",
            with_cart=True,
            with_ramp=False,
            goal_m=-2.0,
            move_start_s=1.0,
            move_duration_s=5.0,
            episode_s=14.0,
        ),
        Scenario(
            name="push_cart_bump",
            with_cart=True,
            with_ramp=False,
            goal_m=2.5,
            move_start_s=1.0,
            move_duration_s=5.0,
            episode_s=16.0,
            bumps=BumpConfig(),
        ),
    )
}

_ID_NAMES = {
    "observer_test": "ObserverTest",
    "ramp_traverse": "RampTraverse",
    "push_cart_ramp": "PushCartRamp",
    "pull_cart": "PullCart",
    "push_cart_bump": "PushCartBump",
}


ENV_IDS: tuple[str, ...] = tuple(s.env_id(v) for v in sorted(VERSIONS) for s in SCENARIOS.values())
ENTRY_POINT = "wipcart.envs.env:WipCartEnv"
# gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point"): the batched env.
VECTOR_ENTRY_POINT = "wipcart.envs.vector:WipCartVectorEnv"
# [project.entry-points."wipcart.envs"] in a package's pyproject: name = "module that
# registers ids of its own" (the value is imported, not called).
ENV_ENTRY_POINT_GROUP = "wipcart.envs"


def get(name: str) -> Scenario:
    """Return the scenario called ``name``; the error lists the valid names."""
    return SCENARIOS[check_choice(name, sorted(SCENARIOS), "scenario")]


_OWN_ID_HINT = (
    f"; or an id of your own, registered with gymnasium.register(id, entry_point="
    f"{ENTRY_POINT!r}, kwargs={{...}}) and given as MODULE:ID, so that wipcart imports the "
    "MODULE that registers it (docs/tutorials/add_a_scenario.md)"
)


def check_env_id(env_id: str, error: type[Exception] = ValueError) -> str:
    """Return ``env_id`` if it makes a wipcart env: one of :data:`ENV_IDS`, or an id of your
    own (module docstring); else raise ``error`` listing the ids."""
    if env_id not in ENV_IDS:
        _preset(env_id, error)
    return env_id


def _preset(env_id: str, error: type[Exception]) -> tuple[str, int]:
    """``(scenario name, version number)`` that ``env_id`` makes; ``error`` if none."""
    if env_id in ENV_IDS:
        number = int(env_id.rsplit("-v", 1)[1])
        return next(s.name for s in SCENARIOS.values() if s.env_id(number) == env_id), number
    spec = _own_spec(env_id, error)
    if spec is None:
        check_choice(env_id, ENV_IDS, "env id", error, _OWN_ID_HINT)  # raises: not among them
    from gymnasium.envs.registration import load_env_creator

    entry = spec.entry_point
    try:
        cls = load_env_creator(entry) if isinstance(entry, str) else entry
    except Exception as err:  # as for the module: say which, no traceback
        raise error(
            f"env id {env_id!r}: its entry point {entry!r} cannot be loaded "
            f"({type(err).__name__}: {err})"
        ) from err
    if ENTRY_POINT not in {f"{c.__module__}:{c.__qualname__}" for c in getattr(cls, "__mro__", ())}:
        raise error(
            f"env id {env_id!r} is registered with the entry point {entry!r}, which is not "
            f"wipcart's env class {ENTRY_POINT} nor a subclass of it; wipcart's commands run "
            "its own env class only"
        )
    defaults = inspect.signature(cls).parameters
    kwargs = {k: defaults[k].default for k in ("scenario", "version")} | dict(spec.kwargs)
    try:  # each error lists the valid ones
        return get(kwargs["scenario"]).name, get_version(kwargs["version"]).number
    except ValueError as err:
        raise error(f"env id {env_id!r} is registered with {err}") from err


def _own_spec(env_id: str, error: type[Exception]) -> Any | None:
    """Gymnasium's spec of ``env_id`` (``module:id`` imports ``module`` first), or None."""
    try:
        import gymnasium as gym
    except ImportError:  # a controller-only install knows wipcart's ids only
        return None
    module, sep, name = env_id.partition(":")
    if sep:
        import_registering(
            module,
            error,
            lambda raised: (
                f"env id {env_id!r}: importing {module!r}, which should register "
                f"{name!r}, raised {raised}"
            ),
        )
    spec = gym.registry.get(name if sep else env_id)
    if spec is None and not sep:
        load_registered_modules(error)
        spec = gym.registry.get(env_id)
    return spec


def import_registering(module: str, error: type[Exception], message: Callable[[str], str]) -> None:
    """Import ``module``, a user's or a package's that registers ids; if the import raises,
    raise ``error`` with ``message("ExcType: text")``, naming the module and no traceback."""
    try:
        importlib.import_module(module)
    except Exception as err:  # not wipcart's code: say which module, no traceback
        raise error(message(f"{type(err).__name__}: {err}")) from err


def load_registered_modules(error: type[Exception] = ValueError) -> None:
    """Import the modules installed packages name under :data:`ENV_ENTRY_POINT_GROUP`
    (each registers ids of its own with ``gymnasium.register``)."""
    import importlib.metadata

    for ep in importlib.metadata.entry_points(group=ENV_ENTRY_POINT_GROUP):
        owner = ep.dist.name if ep.dist else "a package"
        import_registering(
            ep.value,
            error,
            lambda raised, ep=ep, owner=owner: (
                f"entry point {ep.name!r} of "
                f"{ENV_ENTRY_POINT_GROUP} ({owner}) names the module {ep.value!r}, whose import "
                f"raised {raised}"
            ),
        )


def own_env_ids(error: type[Exception] = ValueError) -> list[tuple[str, str, int]]:
    """``(id, scenario name, version number)`` of every id of your own in Gymnasium's
    registry that makes a wipcart env, sorted by id, after importing the modules of
    :func:`load_registered_modules`. Besides wipcart's class, only entry points of modules
    already imported are looked at, so that listing never imports an unrelated env's
    dependencies."""
    import gymnasium as gym

    load_registered_modules(error)
    rows = []
    for env_id, spec in sorted(gym.registry.items()):
        entry = spec.entry_point
        module = entry.partition(":")[0] if isinstance(entry, str) else None
        unloaded = module is not None and entry != ENTRY_POINT and module not in sys.modules
        if env_id in ENV_IDS or unloaded:
            continue
        try:
            rows.append((env_id, *_preset(env_id, error)))
        except error:  # another env class: not a wipcart env
            continue
    return rows


def by_env_id(env_id: str, error: type[Exception] = ValueError) -> Scenario:
    """The scenario ``env_id`` makes."""
    return get(_preset(env_id, error)[0])


def version_of(env_id: str, error: type[Exception] = ValueError) -> Version:
    """The :class:`Version` ``env_id`` makes."""
    return get_version(_preset(env_id, error)[1])


def default_max_episode_steps(
    scenario: Scenario, control_period_s: float = PARAM_SPECS["control_period_s"].default
) -> int:
    """Episode length in env steps at ``control_period_s`` (s; by default the default
    period, which gives the registered ``max_episode_steps``)."""
    if not (math.isfinite(control_period_s) and control_period_s > 0):
        raise ValueError(
            "control_period_s must be a finite period > 0 in seconds (the default is "
            f"{PARAM_SPECS['control_period_s'].default}), got {control_period_s!r}"
        )
    return math.ceil(scenario.episode_s / control_period_s - 1e-9)


def register_envs() -> None:
    """Register every scenario with Gymnasium as ``wipcart/<Scenario>-vN`` for each
    version (idempotent)."""
    import gymnasium as gym

    for version in sorted(VERSIONS):
        for scenario in SCENARIOS.values():
            env_id = scenario.env_id(version)
            if env_id not in gym.registry:
                gym.register(
                    id=env_id,
                    entry_point=ENTRY_POINT,
                    vector_entry_point=VECTOR_ENTRY_POINT,
                    max_episode_steps=default_max_episode_steps(scenario),
                    kwargs={"scenario": scenario.name, "version": version},
                )
