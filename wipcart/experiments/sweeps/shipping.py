"""``wipcart ship``: choose the policy a sweep ships, by a rule fixed before the test split.

The rule (docs/learned.md, "Shipping rule"): for each env of the sweep, rank the method's
training seeds by the RMS error of the policy each run kept, measured on the run's own
learning-curve episodes (fixed train-split seeds; ``manifest.json`` ``selected``), and ship
the median seed (the lower median for an even count; ties broken by the seed). Test and
ood results never enter the choice, so the shipped policy is a typical seed, not the best
one on the benchmark. It needs every seed's job finished (a failed one is left out) and at
least :data:`MIN_SEEDS` that succeeded: of fewer, the lower median is the best.

The model, its normalisation statistics, manifest and learning curve are copied into
``wipcart/agents/pretrained/<Scenario>/<name>/`` with ``shipped.json``: the rule, the
sweep, every seed's score and the one chosen.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from wipcart.agents.policies import PRETRAINED, PRETRAINED_DIR, scenario_dir
from wipcart.core.checks import check_choice
from wipcart.core.errors import UsageError
from wipcart.core.files import json_text, read_json_object, write_text_atomic
from wipcart.experiments.sweeps.leaderboard import read_settings
from wipcart.experiments.sweeps.sweep_config import plan_jobs, read_done

RULE = (
    "median training seed by the kept policy's learning-curve RMS on the run's fixed "
    "train-split episodes (lower median; ties by seed); test and ood never used"
)
SHIPPED_FILES = ("model.zip", "vecnormalize.pkl", "manifest.json", "eval.csv")
REQUIRED_FILES = ("model.zip", "manifest.json")
MIN_SEEDS = 3


def seed_scores(sweep_dir: str | Path, method: str) -> dict[str, list[dict[str, Any]]]:
    """Per env id, the finished seeds of ``method``: ``seed``, ``score_m``, ``run`` (path)."""
    root = Path(sweep_dir)
    cfg = read_settings(root)
    check_choice(method, [m["name"] for m in cfg["methods"]], "method of this sweep", UsageError)
    out: dict[str, list[dict[str, Any]]] = {}
    pending = []
    for job in plan_jobs(cfg):
        if job["controller"] != method:
            continue
        done = read_done(root, job["job_id"])
        if done is None:
            pending.append(job["job_id"])
        if done is None or done.get("status") != "ok":
            continue
        run = root / "jobs" / job["job_id"] / "train" / method
        out.setdefault(job["env_id"], []).append(
            {"seed": job["seed"], "score_m": _kept_score(run), "run": str(run)}
        )
    if pending:
        raise UsageError(
            f"{len(pending)} job(s) of {method} have not finished ({', '.join(pending)}); "
            f"re-run the sweep to finish them first: the median of some seeds is another seed"
        )
    return out


def _retrain(run: Path) -> str:
    """How to retrain the job of ``run``: a job whose done.json exists is never run again."""
    return f"delete {run.parents[1]} and run the sweep again to retrain that job"


def _manifest(run: Path) -> dict[str, Any]:
    try:
        return read_json_object(run / "manifest.json")
    except (OSError, ValueError) as err:
        raise UsageError(f"{run}/manifest.json is damaged ({err!r}); {_retrain(run)}") from err


def _kept_score(run: Path) -> float:
    """The RMS error (m) of the policy the run kept, on its learning-curve episodes."""
    manifest = _manifest(run)
    try:
        kept = manifest.get("selected") or {}
        return float(
            kept.get("rms_tracking_error_m", manifest["final_eval"]["rms_tracking_error_m"])
        )
    except (AttributeError, KeyError, TypeError, ValueError) as err:
        raise UsageError(f"{run}/manifest.json has no score ({err!r}); {_retrain(run)}") from err


def median_seed(scores: list[dict[str, Any]]) -> dict[str, Any]:
    """The entry of the (lower) median score; ties broken by the smaller seed."""
    if not scores:
        raise UsageError("no finished training seed to choose from")
    ranked = sorted(scores, key=lambda s: (s["score_m"], s["seed"]))
    return ranked[(len(ranked) - 1) // 2]


def ship(sweep_dir: str | Path, method: str, name: str, dest: Path = PRETRAINED_DIR) -> list[dict]:
    """Copy each env's median-seed run of ``method`` to ``dest/<Scenario>/<name>/``
    (``<Scenario>-vN`` from ``-v2``, :func:`~wipcart.agents.policies.scenario_dir`).

    ``name`` is a directory of :data:`wipcart.agents.policies.PRETRAINED` (``residual``,
    ``residual_tuned``, ``pure_rl``, ...). Returns one record per env (also ``shipped.json``).
    """
    check_choice(name, sorted(PRETRAINED.values()), "pretrained directory", UsageError)
    # Every env is checked before any is shipped: a refusal leaves the shipped set as it was.
    found = seed_scores(sweep_dir, method)
    envs = sorted(read_settings(Path(sweep_dir))["envs"])
    per_env = [(env_id, found.get(env_id, [])) for env_id in envs]
    chosen_runs = {}
    for env_id, scores in per_env:
        if len(scores) < MIN_SEEDS:
            raise UsageError(
                f"{env_id}: {len(scores)} finished seed(s) of {method}; shipping takes the "
                f"median of at least {MIN_SEEDS} (of fewer it is the best): add seeds"
            )
        chosen = chosen_runs[env_id] = median_seed(scores)
        run = Path(chosen["run"])
        manifest = _manifest(run)
        needed = [*REQUIRED_FILES, *(["vecnormalize.pkl"] if manifest.get("normalize") else [])]
        missing = [f for f in needed if not (run / f).exists()]
        if missing:
            raise UsageError(f"{run} lacks {missing}; {_retrain(run)}")
    records = []
    for env_id, scores in per_env:
        chosen = chosen_runs[env_id]
        target = scenario_dir(env_id, dest) / name
        # Built beside the target and swapped in: no file of the policy shipped before stays.
        staging = target.with_name(f".{name}.shipping")
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir(parents=True)
        for file in SHIPPED_FILES:
            source = Path(chosen["run"]) / file
            if source.exists():
                shutil.copyfile(source, staging / file)
        record = {
            "env_id": env_id,
            "rule": RULE,
            "sweep": str(Path(sweep_dir)),
            "method": method,
            "seed": chosen["seed"],
            "seeds": [{k: s[k] for k in ("seed", "score_m")} for s in scores],
        }
        write_text_atomic(staging / "shipped.json", json_text(record))
        shutil.rmtree(target, ignore_errors=True)
        staging.rename(target)
        records.append(record)
    if not records:
        raise UsageError(f"no finished job of {method} in {sweep_dir}")
    return records
