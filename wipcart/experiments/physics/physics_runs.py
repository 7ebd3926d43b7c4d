"""The runs of the physics convergence study (:mod:`~wipcart.experiments.physics.physics_check`):
a fixed episode set played under one physics setting, on the installed MuJoCo.

One run plays the canonical episode set (paired seeds of
:func:`~wipcart.evaluation.rollout.episode_seed`, the test split) under one *setting*
(:data:`SETTINGS`) on top of one *physics* (:data:`BASES`) with each controller row, and
is written as gzipped JSON per release, physics and setting. Every controller is built
from the env at the default physics, so the rows compared across settings are the same
controllers.

The lost-cart rule is judged from the same trajectories: an episode is played with a
hand that never lets go, and each candidate rule (:data:`GRIP_RULES`, the number of
consecutive 10 ms samples with the grip force beyond ``grip_force_limit_n``) ends a copy
of its trace where that rule would have ended it (:func:`cut_trace`). Up to that step the
trajectory is the one an env with that rule plays (the rule only ends episodes), so the
metrics of the cut trace are that env's, exactly.

The drift guard's digests (:func:`digests`) are a few ``-v1`` and ``-v2`` episodes' figures, which
``tests/test_physics_check.py`` compares with the committed ones.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import gzip
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from wipcart.core.files import json_text, write_atomic
from wipcart.evaluation.metrics import episode_metrics
from wipcart.evaluation.rollout import Trace, episode_seed, rollout
from wipcart.experiments.benchmark.specs import build_policy, controller_name
from wipcart.experiments.throughput import bench

# The canonical episode set: (env id, episodes), test split, episode seeds from 0.
EPISODE_SET: tuple[tuple[str, int], ...] = (
    ("wipcart/PushCartBump-v1", 400),
    ("wipcart/PullCart-v1", 100),
    ("wipcart/PushCartRamp-v1", 100),
)
# The set the headline figures came from: 1000 PushCartBump test episodes.
EPISODE_SETS: dict[str, tuple[tuple[str, int], ...]] = {
    "canonical": EPISODE_SET,
    "bump1000": (("wipcart/PushCartBump-v1", 1000),),
}
SPLIT = "test"
SEED = 0
# Candidate lost-cart rules: consecutive 10 ms control samples beyond the grip limit.
GRIP_RULES: dict[str, int] = {"1 sample (v1)": 1, "20 ms": 2, "30 ms": 3, "50 ms": 5}
# Slip time that no episode reaches: the hand never loses the cart, the rules judge later.
_NEVER_S = 1.0e6
# The id whose env steps per second each setting records.
RATE_ID = "wipcart/PushCartBump-v1"


@dataclasses.dataclass(frozen=True)
class Setting:
    """One physics setting: parameter overrides and MuJoCo ``opt`` / contact overrides.

    ``params`` go to the env's constructor (``physics_timestep_s``); ``opt`` fields are
    written into ``model.opt`` (``integrator`` by its name in ``mjtIntegrator``; not RK4,
    which the env's split step, ``mj_step2`` first, does not run);
    ``contact_solref`` / ``contact_solimp`` replace every geom's and every joint's
    friction-loss ``solref`` / ``solimp`` (the cart wheels' are the only friction losses).
    """

    doc: str
    params: Mapping[str, float] = dataclasses.field(default_factory=dict)
    opt: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    contact_solref: tuple[float, float] | None = None
    contact_solimp: tuple[float, float, float] | None = None

    def on(self, base: Setting) -> Setting:
        """This setting applied on top of ``base`` (this one wins where both set a field)."""
        return Setting(
            f"{base.doc}; {self.doc}",
            params={**base.params, **self.params},
            opt={**base.opt, **self.opt},
            contact_solref=self.contact_solref or base.contact_solref,
            contact_solimp=self.contact_solimp or base.contact_solimp,
        )

    def apply(self, model: mujoco.MjModel) -> None:
        """Write the ``opt`` and contact overrides into ``model``."""
        for name, value in self.opt.items():
            if name == "integrator":
                value = int(getattr(mujoco.mjtIntegrator, f"mjINT_{value.upper()}"))
            setattr(model.opt, name, value)
        if self.contact_solref is not None:
            model.geom_solref[:] = self.contact_solref
            model.dof_solref[:] = self.contact_solref
        if self.contact_solimp is not None:
            model.geom_solimp[:, :3] = self.contact_solimp
            model.dof_solimp[:, :3] = self.contact_solimp


SETTINGS: dict[str, Setting] = {
    "default": Setting("as the physics has it: 2 ms, 100 iterations, 3 noslip iterations"),
    "dt_1ms": Setting("half the timestep", params={"physics_timestep_s": 0.001}),
    "dt_0.5ms": Setting("a quarter of the timestep", params={"physics_timestep_s": 0.0005}),
    "solver_tight": Setting(
        "solver iterations 100 -> 1000, tolerance 1e-8 -> 1e-12, line search 50 -> 200, "
        "noslip 3 -> 30 iterations at tolerance 1e-12",
        opt={
            "iterations": 1000,
            "tolerance": 1e-12,
            "ls_iterations": 200,
            "noslip_iterations": 30,
            "noslip_tolerance": 1e-12,
        },
    ),
    "noslip_off": Setting("no noslip iterations (3 -> 0)", opt={"noslip_iterations": 0}),
    "contact_soft": Setting(
        "MuJoCo's default contact softness: solref 0.02 1, solimp 0.9 0.95 0.001",
        contact_solref=(0.02, 1.0),
        contact_solimp=(0.9, 0.95, 0.001),
    ),
    "implicit": Setting("the implicit integrator", opt={"integrator": "implicit"}),
}


# The physics a setting perturbs: the -v1 model file as it is, or a candidate default.
BASES: dict[str, Setting] = {
    "v1": Setting("the -v1 model file (implicitfast)"),
    "euler": Setting(
        "the Euler integrator (joint damping implicit, the grip's damper explicit)",
        opt={"integrator": "euler"},
    ),
}


def resolve(base: str, setting_name: str) -> Setting:
    """The setting named ``setting_name`` on the physics named ``base``."""
    return SETTINGS[setting_name].on(BASES[base])


class SettingEnv(gym.Wrapper):
    """Applies a :class:`Setting` to the env's compiled model after every reset."""

    def __init__(self, env: gym.Env, setting: Setting) -> None:
        super().__init__(env)
        self._setting = setting

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        physics = self.env.unwrapped.physics
        self._setting.apply(physics.model)
        # The contact overrides reach the constraints at the next mj_fwdPosition.
        mujoco.mj_forward(physics.model, physics.data)
        return obs, info


def first_sustained(over: Sequence[bool], samples: int) -> int | None:
    """The first index that ends ``samples`` consecutive true entries of ``over``, or None."""
    run = 0
    for k, above in enumerate(over):
        run = run + 1 if above else 0
        if run >= samples:
            return k
    return None


def cut_trace(trace: Trace, samples: int, limit_n: float) -> Trace:
    """``trace`` ended where ``samples`` consecutive samples beyond ``limit_n`` first occur
    (that step flagged ``cart_lost``); unchanged if they never do."""
    over = np.abs(np.asarray(trace["grip_force_n"], dtype=float)) > limit_n
    k = first_sustained(over.tolist(), samples)
    if k is None:
        return trace
    columns = {key: np.asarray(values)[: k + 1].copy() for key, values in trace.columns.items()}
    columns["cart_lost"][k] = True
    return dataclasses.replace(
        trace, steps=k + 1, terminated=True, truncated=False, columns=columns
    )


def _episode_record(trace: Trace) -> dict[str, Any]:
    limit = trace.params["grip_force_limit_n"]
    grip = np.abs(np.asarray(trace["grip_force_n"], dtype=float))
    record: dict[str, Any] = {"peak_grip_force_n": float(grip.max())}
    for rule, samples in GRIP_RULES.items():
        m = episode_metrics(cut_trace(trace, samples, limit))
        record[rule] = {
            "rms_tracking_error_m": m["rms_tracking_error_m"],
            "fell": m["fell"],
            "cart_lost": m["cart_lost"],
            "physics_error": m["physics_error"],
            "safety_events": m["safety_events"],
        }
    return record


# Envs and policies per worker process, keyed by (base, setting, controller, env id).
_CACHE: dict[tuple[str, str, str, str], tuple[gym.Env, Any]] = {}


def _play(task: tuple[str, str, str, str, range]) -> list[dict[str, Any]]:
    base, setting_name, spec, env_id, episodes = task
    key = (base, setting_name, spec, env_id)
    if key not in _CACHE:
        setting = resolve(base, setting_name)
        params = {**setting.params, "grip_slip_time_s": _NEVER_S}
        env = SettingEnv(gym.make(env_id, split=SPLIT, params=params), setting)
        # Built at the default physics: every setting plays the same controller.
        with gym.make(env_id, split=SPLIT) as reference_env:
            _CACHE[key] = (env, build_policy(spec, reference_env))
    env, policy = _CACHE[key]
    return [
        _episode_record(rollout(env, policy, seed=episode_seed(SEED, env_id, i))) for i in episodes
    ]


def run_setting(
    base: str,
    setting_name: str,
    controllers: Sequence[str],
    *,
    episode_set: Sequence[tuple[str, int]] = EPISODE_SET,
    workers: int = 1,
    chunk: int = 25,
) -> dict[str, Any]:
    """Play ``episode_set`` under one setting with each controller; the per-episode records."""
    setting = resolve(base, setting_name)
    tasks = [
        (base, setting_name, spec, env_id, range(start, min(start + chunk, episodes)))
        for spec in controllers
        for env_id, episodes in episode_set
        for start in range(0, episodes, chunk)
    ]
    if workers == 1:
        results = [_play(task) for task in tasks]
    else:
        with cf.ProcessPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(_play, tasks))
    episodes: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for (_, _, spec, env_id, _), records in zip(tasks, results, strict=True):
        episodes.setdefault(controller_name(spec), {}).setdefault(env_id, []).extend(records)
    rows = {
        name: {env_id: columns(records) for env_id, records in per_env.items()}
        for name, per_env in episodes.items()
    }
    return {
        "mujoco": mujoco.__version__,
        "env_steps_per_s": setting_rate(setting),
        "base": base,
        "setting": setting_name,
        "doc": setting.doc,
        "split": SPLIT,
        "seed": SEED,
        "episode_set": [list(e) for e in episode_set],
        "rows": rows,
    }


def setting_rate(setting: Setting, steps: int = 20000, env_id: str = RATE_ID) -> float:
    """Env steps per second of ``env_id`` under ``setting`` (one process, as ``wipcart
    bench`` times an env: a balancing state feedback in plain floats)."""
    params = {**setting.params, "grip_slip_time_s": _NEVER_S}
    env = SettingEnv(gym.make(env_id, params=params), setting)
    rate, _, _ = bench.env_rate(env, steps)
    env.close()
    return rate


def measure_rates(out: Path) -> list[Path]:
    """Measure again the steps per second of every run of the installed release under
    ``out``, one after another (a run's own figure is taken while the machine may be busy
    with other runs); rewrite each run with its new figure."""
    paths = sorted(out.glob(f"mujoco-{mujoco.__version__}/*/*.json.gz"))
    for path in paths:
        run = read_run(path)
        run["env_steps_per_s"] = setting_rate(resolve(run["base"], run["setting"]))
        write_run(run, out)
    return paths


def run_path(out: Path, release: str, base: str, setting_name: str) -> Path:
    """Where the run of ``setting_name`` on ``base`` with MuJoCo ``release`` is written."""
    return out / f"mujoco-{release}" / base / f"{setting_name}.json.gz"


def read_run(path: Path) -> dict[str, Any]:
    """A run as :func:`write_run` wrote it."""
    return json.loads(gzip.decompress(Path(path).read_bytes()))


def write_run(result: Mapping[str, Any], out: Path) -> Path:
    """Write a run as gzipped JSON (a run holds some 10^5 figures)."""
    path = run_path(out, result["mujoco"], result["base"], result["setting"])
    path.parent.mkdir(parents=True, exist_ok=True)
    # mtime=0: the same run gives the same bytes.
    data = gzip.compress(json_text(result).encode(), mtime=0)
    write_atomic(path, lambda p: Path(p).write_bytes(data))
    return path


def columns(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per-episode records as columns: ``{"peak_grip_force_n": [...], rule: {figure: [...]}}``."""
    out: dict[str, Any] = {"peak_grip_force_n": [r["peak_grip_force_n"] for r in records]}
    for rule in GRIP_RULES:
        out[rule] = {key: [r[rule][key] for r in records] for key in records[0][rule]}
    return out


# The drift guard's episodes (tests/test_physics_check.py): a few of each cart id of both
# versions, under the paper's controller; PushCartBump-v1's episode 242 loses the cart on
# MuJoCo 4.1.0 (a damper spike, docs/physics.md).
DIGEST_EPISODES: dict[str, tuple[int, ...]] = {
    f"wipcart/{name}-v{version}": episodes
    for version in (1, 2)
    for name, episodes in (
        ("PushCartBump", (0, 1, 2, 3, 242)),
        ("PullCart", (0, 1)),
        ("PushCartRamp", (0, 1)),
    )
}
DIGEST_CONTROLLER = "lqr_dob_ff"
# Compared to a relative tolerance (floats) and exactly (counts).
DIGEST_FLOATS = ("rms_tracking_error_m", "peak_grip_force_n")
DIGEST_COUNTS = ("failed", "fell", "cart_lost", "safety_events", "false_alarms", "episode_steps")


def digests() -> dict[str, Any]:
    """The drift guard's figures of :data:`DIGEST_EPISODES` on the installed MuJoCo."""
    out: dict[str, Any] = {"mujoco": mujoco.__version__, "controller": DIGEST_CONTROLLER}
    for env_id, episodes in DIGEST_EPISODES.items():
        with gym.make(env_id, split=SPLIT) as env:
            policy = build_policy(DIGEST_CONTROLLER, env)
            for i in episodes:
                m = episode_metrics(rollout(env, policy, seed=episode_seed(SEED, env_id, i)))
                figures = {k: m[k] for k in (*DIGEST_FLOATS, *DIGEST_COUNTS)}
                out[f"{env_id} episode {i}"] = figures
    return out
