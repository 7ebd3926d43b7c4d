"""``wipcart tune``: the paper's structure with its free parameters searched on the train split.

``lqr_dob_ff_tuned`` is LQR + the identified-``D`` observer + Eq. 15, optionally
with the two-degree-of-freedom reference feedforward. Its free parameters (the
four LQR weights, the observer's 2 % settling time, the feedforward on/off) are
chosen per scenario by Optuna's TPE sampler (seeded, one trial at a time, so a
run repeats exactly), on :data:`TUNING_EPISODES` episodes of the **train**
split drawn from seed :data:`TUNING_SEED` (the benchmark's test episodes come
from seed 0 and are never seen):

- objective: mean RMS tracking error (m) over the episodes, failures scored over
  the registered length (:mod:`wipcart.evaluation.metrics`);
- constraints: no more failures and no more safety events than ``lqr_dob_ff`` on the
  same episodes, torque saturation on at most 1 % of steps, and a sampled linear loop
  that stays stable for gains scaled by 0.5-2 and for one extra period of delay
  (:func:`wipcart.baselines.lqr.sampled_loop_margins`); from ``-v2`` (real sensing)
  robustness is a constraint of the search too (:mod:`~wipcart.calibration.hard_sensing`):
  gain margin >= 6 dB and phase margin >= 30 deg at the plant input of the sampled loop
  with the id's delay (:func:`wipcart.baselines.margins.margins`), and with 2 extra
  periods of delay and at ``sensor_noise_scale=2`` no failure, no worse RMS and no more
  safety events than ``lqr_dob_ff`` on the same episodes (a row that tracks well only on
  the default sensing and collapses, or floods the detector, when sensing gets worse is
  not a candidate);
- validation: the :data:`VALIDATED` best feasible settings and the feasible starting
  settings are run again on :data:`VALIDATION_EPISODES` other train episodes (seed set
  :data:`VALIDATION_SEED`), and the best that meets the constraints there is chosen
  (:func:`_validate`).

For every candidate ``D`` is identified anew by the experiments of
:mod:`~wipcart.calibration.identify`, as the paper's method prescribes for new
gains. The first trials are the paper's own settings (with and without the
feedforward) and a stiffer position loop (:data:`STIFF_Q`), so the search starts
from them and can only improve on the paper's settings.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import io
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from wipcart.baselines import calibrated
from wipcart.baselines.controllers import OBSERVER_SETTLING_S
from wipcart.baselines.linear_model import LinearModel
from wipcart.baselines.lqr import calibrated_weights, lqr_gains, sampled_loop_margins
from wipcart.calibration import hard_sensing
from wipcart.calibration.factory import controller as make_controller
from wipcart.calibration.identify import paper_direction
from wipcart.calibration.tune_settings import check_settings
from wipcart.core.errors import UsageError, install_hint
from wipcart.core.files import write_text_atomic
from wipcart.core.progress import progress_bar
from wipcart.evaluation.metrics import episode_metrics
from wipcart.evaluation.rollout import episode_seed, rollout

TUNING_SEED = 1
TUNING_EPISODES = 16
VALIDATION_SEED = 2  # another disjoint set of train episodes, for the best candidates
VALIDATION_EPISODES = 64
VALIDATED = 10
TRIALS = 100
MAX_SATURATION = 0.01
SPACE = {  # log-uniform ranges of the LQR weights, 1/rad^2 and 1/(rad/s)^2 (R = 1)
    "q_pitch": (1.0, 1e5),
    "q_wheel": (0.1, 1e7),
    "q_pitch_rate": (1e-3, 100.0),
    "q_wheel_rate": (1e-2, 1e4),
}
SETTLING_RANGE_S = (0.2, 8.0)
UNSTABLE_PENALTY_M = 100.0  # objective of a candidate whose sampled loop is not robust
STIFF_Q = (100.0, 1000.0, 1.0, 10.0)  # a stiffer position loop, a second starting point

_ENVS: dict[tuple, Any] = {}


def _episode(task: tuple[str, dict[str, float], dict[str, Any], int]) -> dict[str, float]:
    env_id, overrides, settings, seed = task
    sensing = settings.pop("sensing", {})
    key = (env_id, tuple(sorted(overrides.items())), tuple(sorted(sensing.items())))
    if key not in _ENVS:
        _ENVS[key] = gym.make(env_id, params=overrides, **sensing)
    env = _ENVS[key]
    name = settings.pop("name", "lqr_dob_ff")
    # The factory identifies D for a robot without shipped data (a --param search).
    controller = make_controller(name, env, **settings)
    return episode_metrics(rollout(env, controller, seed=seed, options={"split": "train"}))


def _totals(metrics: list[dict[str, float]]) -> dict[str, float]:
    return {
        "rms_m": float(np.mean([m["rms_tracking_error_m"] for m in metrics])),
        "failures": int(sum(m["failed"] for m in metrics)),
        "safety_events": int(sum(m["safety_events"] for m in metrics)),
        "saturation": float(np.mean([m["torque_saturation_fraction"] for m in metrics])),
    }


def search(
    env_id: str,
    *,
    trials: int = TRIALS,
    episodes: int = TUNING_EPISODES,
    seed: int = 0,
    workers: int = 2,
    params: Mapping[str, float] | None = None,
    validation_episodes: int = VALIDATION_EPISODES,
    log_dir: Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the search for ``env_id``; return the data entry and the trial log (see module doc).

    ``params`` override the env's nominal parameters (``gym.make(env_id, params=...)``), for
    another robot. With ``log_dir`` the trial log is also written to
    ``log_dir/trials_<env>.csv`` (e.g. ``trials_PullCart-v1.csv``, replacing an earlier one;
    its path is returned as ``trial_log``); the folder is made once the inputs are checked,
    before the search, so that a ``log_dir`` that cannot be one fails in seconds.
    ``progress`` shows a bar of the trials on stderr.
    """
    try:
        import optuna
    except ImportError as err:
        raise UsageError(f"wipcart tune needs Optuna: {install_hint('tune')}") from err
    chosen = check_settings(
        env_id=env_id,
        trials=trials,
        episodes=episodes,
        seed=seed,
        workers=workers,
        validation_episodes=validation_episodes,
    )
    counts = chosen.model_dump(exclude={"env_id", "workers"})  # what the entry records
    overrides = dict(params or {})
    robot = _robot(env_id, overrides)
    if log_dir is not None:
        Path(log_dir).mkdir(parents=True, exist_ok=True)
    seeds = [episode_seed(TUNING_SEED, env_id, i) for i in range(chosen.episodes)]
    check_seeds = [
        episode_seed(VALIDATION_SEED, env_id, i) for i in range(chosen.validation_episodes)
    ]
    start = time.perf_counter()
    pool = cf.ProcessPoolExecutor(max_workers=chosen.workers) if chosen.workers > 1 else None

    def run(settings: dict[str, Any], on: list[int] = seeds) -> dict[str, float]:
        tasks = [(env_id, overrides, dict(settings), s) for s in on]
        results = list(pool.map(_episode, tasks)) if pool else [_episode(t) for t in tasks]
        return _totals(results)

    try:
        reference = run({"name": "lqr_dob_ff"})
        hard = hard_sensing.setup(env_id, overrides)
        hard_sensing.add_references(hard, run, {"tuning": seeds, "validation": check_seeds})
        complete, outcome = _study(
            optuna,
            env_id,
            seed=chosen.seed,
            trials=chosen.trials,
            robot=robot,
            run=run,
            hard=hard,
            reference=reference,
            check_seeds=check_seeds,
            progress=progress,
        )
    finally:
        if pool:
            pool.shutdown()
    outcome["wall_time_s"] = round(time.perf_counter() - start, 1)
    search_record = _search_record(env_id, counts, overrides=overrides, **outcome)
    result = {
        "entry": _entry(env_id, robot, outcome["best"], search_record),
        "trials_csv": _trials_csv(complete),
    }
    if log_dir is not None:
        log = Path(log_dir) / f"trials_{env_id.split('/')[1]}.csv"
        write_text_atomic(log, result["trials_csv"])
        result["trial_log"] = str(log)
    return result


def _study(
    optuna: Any,
    env_id: str,
    *,
    seed: int,
    trials: int,
    robot: dict[str, Any],
    run: Any,
    hard: dict[str, Any] | None,
    reference: dict[str, float],
    check_seeds: list[int],
    progress: bool,
) -> tuple[list[Any], dict[str, Any]]:
    """Optuna's study from the starting settings, then the validation of its best feasible
    trials; return the complete trials and what the search record keeps of the outcome."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=seed))
    starts = _enqueue_starts(study, robot["paper_q"])
    with progress_bar(trials, unit=" trial", desc="tune", enabled=progress) as bar:
        count = [lambda *_: bar.update(1)]  # one per trial finished
        study.optimize(_objective(robot, run, reference, hard), n_trials=trials, callbacks=count)
    complete = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    done = [t for t in complete if t.user_attrs["robust"]]
    feasible = [t for t in done if max(t.user_attrs["constraints"]) <= 0]
    if not feasible:
        raise UsageError(f"no feasible setting in {trials} trials for {env_id}; raise --trials")
    best, checked = _validate(feasible, run, seeds=check_seeds, n_starts=starts, hard=hard)
    return complete, {
        "feasible_trials": len(feasible),
        "sampler": f"optuna {optuna.__version__} TPESampler(seed={seed})",
        "candidates": checked,
        "best": best,
        "reference": reference,
        "unconstrained": min(done, key=lambda t: t.value),
        "hard": hard,
    }


def _robot(env_id: str, overrides: dict[str, float]) -> dict[str, Any]:
    """The robot the search tunes for: its parameters, control period (s), linear model and
    the paper's LQR weights; a robot the paper's design cannot take fails here, not in a
    worker."""
    try:
        env = gym.make(env_id, params=overrides)
        p, dt = dict(env.unwrapped.nominal_params), env.unwrapped.dt
        env.close()
        model = LinearModel.from_params(p)
        return {"params": p, "dt": dt, "model": model, "paper_q": calibrated_weights(model)}
    except ValueError as err:
        raise UsageError(str(err)) from err


def _enqueue_starts(study: Any, paper_q: np.ndarray) -> int:
    """Queue the starting settings (the paper's and STIFF_Q, each with and without the
    reference feedforward); return how many."""
    starts = (
        (paper_q.tolist(), False),
        (paper_q.tolist(), True),
        (STIFF_Q, False),
        (STIFF_Q, True),
    )
    for q, ff in starts:
        study.enqueue_trial(
            {
                **dict(zip(SPACE, q, strict=True)),
                "observer_settling_s": OBSERVER_SETTLING_S,
                "reference_feedforward": ff,
            }
        )
    return len(starts)


def _objective(
    robot: dict[str, Any], run: Any, reference: dict[str, float], hard: dict[str, Any] | None
) -> Any:
    """The trial's objective (mean RMS, m) with its constraints set on the trial."""
    model, p = robot["model"], robot["params"]

    def objective(trial: Any) -> float:
        q = [trial.suggest_float(k, *rng, log=True) for k, rng in SPACE.items()]
        trial.suggest_float("observer_settling_s", *SETTLING_RANGE_S, log=True)
        trial.suggest_categorical("reference_feedforward", [False, True])
        margins = sampled_loop_margins(model, lqr_gains(model, q), robot["dt"])
        trial.set_user_attr("robust", margins["robust"])
        if not margins["robust"]:  # never run: an unstable loop is not a candidate
            _constrain(trial, [0.0, 0.0, 0.0, 1.0] + [0.0] * (0 if hard is None else 8))
            return UNSTABLE_PENALTY_M
        d, _ = paper_direction(p, q)
        trial.set_user_attr("D_identified", d.ravel().tolist())
        totals = run(_settings(trial))
        for key, value in totals.items():
            trial.set_user_attr(key, value)
        values = [
            float(totals["failures"] - reference["failures"]),
            float(totals["safety_events"] - reference["safety_events"]),
            totals["saturation"] - MAX_SATURATION,
            0.0,
        ]
        if hard is not None:
            values += _sensing_constraints(trial, hard, run)
        _constrain(trial, values)
        return totals["rms_m"]

    return objective


def _entry(
    env_id: str, robot: dict[str, Any], best: Any, search_record: dict[str, Any]
) -> dict[str, Any]:
    """The data entry of the best trial for ``robot`` (the shipped file's format)."""
    return {
        "robot": calibrated.robot_key(robot["params"]),
        "env_id": env_id,
        "q_diag": [best.params[k] for k in SPACE],
        "observer_settling_s": best.params["observer_settling_s"],
        "reference_feedforward": best.params["reference_feedforward"],
        "D_identified": best.user_attrs["D_identified"],
        "search": search_record,
    }


def _search_record(
    env_id: str,
    counts: dict[str, int],
    *,
    overrides: dict[str, float],
    hard: dict[str, Any] | None,
    feasible_trials: int,
    sampler: str,
    wall_time_s: float,
    candidates: list[dict],
    best: Any,
    reference: dict[str, float],
    unconstrained: Any,
) -> dict[str, Any]:
    """The entry's ``search``: how to rerun it, what it minimised under which constraints,
    and what it found (``best``, ``unconstrained``: optuna trials)."""
    episodes, validation_episodes = counts["episodes"], counts["validation_episodes"]
    return {
        "command": _command(env_id, overrides=overrides, **counts),
        "objective": "mean RMS tracking error [m], train split",
        "constraints": _constraints_text(hard),
        "episodes": episodes,
        "episode_seeds": f"episode_seed({TUNING_SEED}, env_id, i), i < {episodes}",
        "trials": counts["trials"],
        "feasible_trials": feasible_trials,
        "sampler": sampler,
        "wall_time_s": wall_time_s,
        "validation": {
            "episodes": validation_episodes,
            "episode_seeds": f"episode_seed({VALIDATION_SEED}, env_id, i), i < "
            f"{validation_episodes}",
            "candidates": candidates,
        },
        "best_trial": best.number,
        "best": _trial_summary(best),
        "reference_lqr_dob_ff": reference,
        "best_ignoring_constraints": _trial_summary(unconstrained),
    }


def _command(
    env_id: str,
    *,
    trials: int,
    episodes: int,
    seed: int,
    validation_episodes: int,
    overrides: dict[str, float],
) -> str:
    """The ``wipcart tune`` command that reruns this search."""
    validation = (
        f" --validation-episodes {validation_episodes}"
        if validation_episodes != VALIDATION_EPISODES
        else ""
    )
    robot = "".join(f" --param {k}={v}" for k, v in sorted(overrides.items()))
    return (
        f"wipcart tune --env {env_id} --trials {trials} --episodes {episodes} --seed {seed}"
        f"{validation}{robot} --write"
    )


def _constraints_text(hard: dict[str, Any] | None) -> str:
    """The search's constraints in words, as the entry records them."""
    text = (
        "failures and safety events <= lqr_dob_ff's on the same episodes; "
        "torque saturation <= 1 % of steps; stable for gains x0.5-2 and one period of "
        "delay; the same (but stability) on the validation episodes"
    )
    return text if hard is None else f"{text}; {hard_sensing.constraints_text(hard)}"


def _settings(trial: Any) -> dict[str, Any]:
    return {
        "name": "lqr_dob_ff_tuned",
        "q_diag": [trial.params[k] for k in SPACE],
        "observer_settling_s": trial.params["observer_settling_s"],
        "reference_feedforward": trial.params["reference_feedforward"],
        "disturbance_direction": trial.user_attrs["D_identified"],
    }


def _validate(
    feasible: list[Any],
    run: Any,
    *,
    seeds: list[int],
    n_starts: int,
    hard: dict[str, Any] | None,
) -> tuple[Any, list[dict]]:
    """The best of the search's :data:`VALIDATED` best feasible trials and its feasible
    starting settings (the first ``n_starts`` trials) that stays feasible on
    :data:`VALIDATION_EPISODES` fresh train episodes (no more failures or safety events than
    ``lqr_dob_ff`` on the same episodes, saturation on at most 1 % of steps, and from
    ``-v2`` those of :mod:`~wipcart.calibration.hard_sensing`): a setting that fails only
    on episodes the search never saw is not chosen. The starting settings are validated
    whatever their rank, so the tuned row is never worse on the validation episodes than
    the paper's gains with the feedforward (``lqr_dob_ff_2dof``) when that setting passes.
    Trial 0, the paper's own settings, always passes: it is the fallback."""
    reference = run({"name": "lqr_dob_ff"}, seeds)
    candidates = sorted(feasible, key=lambda t: t.value)[:VALIDATED]
    candidates += [t for t in feasible if t.number < n_starts and t not in candidates]
    checked = [
        _validation_row(trial, run, seeds=seeds, reference=reference, hard=hard)
        for trial in candidates
    ]
    chosen = min((c for c in checked if c["feasible"]), key=lambda c: c["rms_m"])
    checked.append({"reference_lqr_dob_ff": reference})
    return next(t for t in candidates if t.number == chosen["trial"]), checked


def _validation_row(
    trial: Any,
    run: Any,
    *,
    seeds: list[int],
    reference: dict[str, float],
    hard: dict[str, Any] | None,
) -> dict[str, Any]:
    """One candidate's totals on the validation episodes and whether it stays feasible."""
    totals = run(_settings(trial), seeds)
    ok = (
        totals["failures"] <= reference["failures"]
        and totals["safety_events"] <= reference["safety_events"]
        and totals["saturation"] <= MAX_SATURATION
    )
    row = {"trial": trial.number, **totals}
    if hard is not None:
        hard_values = hard_sensing.sensing_values(_settings(trial), run, hard=hard, on="validation")
        ok = ok and max(hard_values.values()) <= 0
        row.update(hard_values)
    return {**row, "feasible": ok}


CONSTRAINTS = ("failures", "extra_safety_events", "saturation_over_1_percent", "not_robust")


def _constrain(trial: Any, values: list[float]) -> None:
    """Feasible when every value is <= 0 (Optuna's convention; TPE models them)."""
    for key, value in zip(CONSTRAINTS + hard_sensing.CONSTRAINTS, values, strict=False):
        trial.set_constraint(key, value)
    trial.set_user_attr("constraints", values)


def _sensing_constraints(trial: Any, hard: dict[str, Any], run: Any) -> list[float]:
    """The trial's values of :data:`wipcart.calibration.hard_sensing.CONSTRAINTS`, recorded
    as its attributes (feasible when <= 0)."""
    values = hard_sensing.constraints(_settings(trial), run, hard=hard)
    for key, value in values.items():
        trial.set_user_attr(key, value)
    return [values[key] for key in hard_sensing.CONSTRAINTS]


def _trial_summary(trial: Any) -> dict[str, Any]:
    keys = ("rms_m", "failures", "safety_events", "saturation")
    return {"trial": trial.number, **{k: trial.user_attrs.get(k) for k in keys}, **trial.params}


def _trials_csv(trials: list[Any]) -> str:
    columns = ["trial", *SPACE, "observer_settling_s", "reference_feedforward", "robust"]
    columns += ["rms_m", "failures", "safety_events", "saturation", "feasible"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for t in trials:
        feasible = max(t.user_attrs["constraints"]) <= 0
        attrs = {**t.params, **t.user_attrs, "trial": t.number, "feasible": int(feasible)}
        w.writerow([attrs.get(c, "") for c in columns])
    return buf.getvalue()


def write_entry(entry: dict[str, Any]) -> None:
    """Store ``entry`` in the shipped ``tuned.json``, replacing one for the same robot and env."""
    calibrated.store(
        calibrated.TUNED_FILE,
        entry,
        "lqr_dob_ff_tuned: LQR weights (R = 1), observer settling time (s), reference "
        "feedforward and the D identified for those gains, per robot and env id; written by "
        "`wipcart tune --write`, read by wipcart.baselines.calibrated.",
        key=("robot", "env_id"),
        sort_by="env_id",
    )
