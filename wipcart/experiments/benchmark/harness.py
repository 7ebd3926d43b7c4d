"""The paired benchmark harness (``wipcart benchmark``): run, resume, write the results.

Pairing: episode ``i`` of env ``E`` uses the seed
``SeedSequence([seed, crc32(E), i])`` for every controller, and the env draws
all of an episode's randomness (cart parameters, bump schedule) from that
seed, so controllers face identical episodes. Episode results depend on
nothing else, so they are the same whichever worker runs them and in
whatever order; ``episodes.csv`` (:mod:`~wipcart.experiments.benchmark.results`) is
written sorted, atomically, after every finished batch, and a re-run of the
same command skips what is there. Controllers are given as specs
(:mod:`~wipcart.experiments.benchmark.specs`); statistics and tables come from
:mod:`~wipcart.experiments.benchmark.summary`.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wipcart.core.files import (
    check_out_kind,
    json_text,
    read_json_object,
    write_atomic,
    write_text_atomic,
)
from wipcart.core.progress import progress_bar
from wipcart.core.version import __version__
from wipcart.evaluation.metrics import episode_metrics
from wipcart.evaluation.rollout import EXAMPLE_TRACE_COLUMNS, episode_seed, rollout
from wipcart.experiments.benchmark import plots
from wipcart.experiments.benchmark.results import read_csv, write_csv
from wipcart.experiments.benchmark.specs import (
    BenchmarkError,
    ControllerSpec,
    build_policy,
    check_settings,
    controller_name,
    fingerprint,
    make_checked_env,
)
from wipcart.experiments.benchmark.summary import benchmark_summary, summary_markdown

SETTINGS_FILE = "benchmark.json"  # the folder's settings, written first: its kind's marker
# Each (env, controller)'s env and policy, built once per process and reset for every
# episode; keyed by the spec's fingerprint: another factory or model under the same name is
# another key. The run fills it while checking its input, so a run with one worker builds
# nothing twice and forked workers start with it.
_CACHE: dict[tuple[str, str, str], tuple[Any, Any]] = {}


def _cache_key(fp: str, env_id: str, env_kwargs: Mapping[str, Any]) -> tuple[str, str, str]:
    return fp, env_id, json.dumps(env_kwargs, sort_keys=True)


def _built(
    spec: ControllerSpec, fp: str, env_id: str, *, split: str, env_kwargs: Mapping[str, Any]
) -> tuple[Any, Any]:
    """The env and policy of (``env_id``, ``spec``), built on first use."""
    key = _cache_key(fp, env_id, env_kwargs)
    if key not in _CACHE:
        env = make_checked_env(env_id, split=split, env_kwargs=env_kwargs)
        _CACHE[key] = (env, build_policy(spec, env))
    return _CACHE[key]


def _run_task(task: tuple) -> dict[str, Any]:
    spec, fp, env_id, env_kwargs, episode, seed, split, keep_trace = task
    env, policy = _built(spec, fp, env_id, split=split, env_kwargs=env_kwargs)
    trace = rollout(env, policy, seed=seed, options={"split": split})
    row: dict[str, Any] = {
        "controller": controller_name(spec),
        "env_id": env_id,
        "episode": episode,
        "seed": seed,
        **episode_metrics(trace),
    }
    for k, v in trace.params.items():
        row[f"param_{k}"] = v
    row["bump_schedule"] = json.dumps(trace.bump_schedule, sort_keys=True)
    out = {"row": row}
    if keep_trace:
        out["trace"] = {k: trace[k] for k in EXAMPLE_TRACE_COLUMNS}
    return out


def benchmark(
    env_ids: Sequence[str],
    controllers: Sequence[ControllerSpec],
    *,
    episodes: int = 100,
    split: str = "test",
    out_dir: str | os.PathLike[str] = "benchmark",
    workers: int = 2,
    seed: int = 0,
    progress: bool = True,
    env_kwargs: Mapping[str, Any] | None = None,
    figures: bool = True,
    bar: Any = None,
) -> dict[str, Any]:
    """Run (or resume) the paired benchmark; write the result files; return the summary.

    ``env_kwargs`` go to every ``gym.make`` (e.g. ``sensor_noise_scale``,
    ``action_delay_steps`` for a robustness test); the controllers are built for the
    env's nominal robot, so they do not know of them. ``figures=False`` skips the
    distribution and example-episode figures (a robustness grid draws its own).
    ``progress`` shows a bar of the episodes (envs x controllers x ``episodes``, those
    done before counted as done) on stderr; a ``bar`` given (a robustness grid's, of
    :func:`~wipcart.core.progress.progress_bar`) counts them instead and stays open.
    """
    env_ids = list(env_ids)
    controllers = list(controllers)
    env_kwargs = dict(env_kwargs or {})
    check_settings(
        env_ids, controllers, episodes=episodes, workers=workers, split=split, env_kwargs=env_kwargs
    )
    names = [controller_name(c) for c in controllers]
    out = Path(out_dir)
    fps = {n: fingerprint(c, env_ids) for n, c in zip(names, controllers, strict=True)}
    for env_id in env_ids:  # every env and policy built, so bad input fails before any file
        for spec, name in zip(controllers, names, strict=True):
            _built(spec, fps[name], env_id, split=split, env_kwargs=env_kwargs)
    settings = {
        "env_ids": env_ids,
        "controllers": names,
        "episodes": episodes,
        "split": split,
        "seed": seed,
        "env_kwargs": env_kwargs,
        "wipcart_version": __version__,
        "fingerprints": fps,
    }
    rows, done, settings["fingerprints"] = _earlier_results(out, settings)
    out.mkdir(parents=True, exist_ok=True)
    (out / "traces").mkdir(exist_ok=True)
    write_text_atomic(out / SETTINGS_FILE, json.dumps(settings, indent=2))

    tasks = [
        # Episode 0 of each controller keeps its trace, as an example trajectory.
        (spec, fps[name], env_id, env_kwargs, i, episode_seed(seed, env_id, i), split, i == 0)
        for env_id in env_ids
        for spec, name in zip(controllers, names, strict=True)
        for i in range(episodes)
        if (name, env_id, i) not in done
    ]
    total = len(env_ids) * len(names) * episodes
    traces: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    with _counting(bar, total, done=total - len(tasks), enabled=progress) as counter:
        _run(tasks, rows, traces, out, names, workers=workers, bar=counter)
    wanted = [r for r in rows if r["controller"] in names and int(r["episode"]) < episodes]
    summary = benchmark_summary(wanted, names, env_ids)
    summary["settings"] = settings
    markdown = summary_markdown(summary)
    drawn = []
    if figures:
        shown = _example_traces(out, traces, names, env_ids)
        drawn = plots.benchmark_figures(out, wanted, names, env_ids, shown)
    write_text_atomic(out / "summary.json", json_text(summary))
    write_text_atomic(out / "summary.md", markdown)
    return {**summary, "markdown": markdown, "figures": drawn}


def _trace_path(out: Path, env_id: str, name: str) -> Path:
    return out / "traces" / f"{env_id.split('/')[1]}__{name}.npz"


def _example_traces(
    out: Path,
    traces: Mapping[tuple[str, str], Mapping[str, np.ndarray]],
    names: Sequence[str],
    env_ids: Sequence[str],
) -> dict[tuple[str, str], Mapping[str, np.ndarray]]:
    """Episode 0 of each (env id, controller): this run's from memory, an earlier run's (a
    resumed folder) from its file; absent if neither has it."""
    shown = {}
    for env_id in env_ids:
        for name in names:
            path = _trace_path(out, env_id, name)
            if (env_id, name) in traces:
                shown[env_id, name] = traces[env_id, name]
            elif path.exists():
                with np.load(path) as saved:
                    shown[env_id, name] = dict(saved)
    return shown


def _earlier_results(
    out: Path, settings: dict[str, Any]
) -> tuple[list[dict[str, Any]], set[tuple[str, str, int]], dict[str, str]]:
    """The rows a run into ``out`` resumes from, the (controller, env id, episode) they hold
    and the fingerprints to record; BenchmarkError if ``out`` holds something else."""
    settings_path = out / SETTINGS_FILE
    fps = settings["fingerprints"]
    check_out_kind(out, settings_path.name, BenchmarkError)
    try:  # read before anything is written: a foreign or broken folder is refused untouched
        old = read_json_object(settings_path) if settings_path.exists() else None
        rows = read_csv(out / "episodes.csv")
        done = {(r["controller"], r["env_id"], int(r["episode"])) for r in rows}
    except (ValueError, TypeError, KeyError, IsADirectoryError) as err:
        raise BenchmarkError(
            f"{out} holds files that are not a wipcart benchmark's ({type(err).__name__}: "
            f"{err}); choose another --out, or delete it to recompute"
        ) from err
    if old is None:
        return rows, done, fps
    keys = ("env_ids", "split", "seed", "env_kwargs", "wipcart_version")
    if {k: old.get(k) for k in keys} != {k: settings[k] for k in keys}:
        raise BenchmarkError(
            f"{out} holds a benchmark with other settings "
            f"({ {k: old.get(k) for k in keys} }); choose another --out"
        )
    changed = [n for n, f in fps.items() if old.get("fingerprints", {}).get(n, f) != f]
    if changed:
        raise BenchmarkError(
            f"{out} holds results of another version of {changed} (its spec, model files "
            "or wipcart's source changed since); choose another --out, delete it to "
            "recompute, or rename the controller"
        )
    return rows, done, {**old.get("fingerprints", {}), **fps}


def _run(
    tasks: list,
    rows: list[dict[str, Any]],
    traces: dict[tuple[str, str], dict[str, np.ndarray]],
    out: Path,
    names: list[str],
    *,
    workers: int,
    bar: Any,
) -> None:
    if not tasks:
        return
    pending_write = 0

    def collect(result: dict[str, Any]) -> None:
        nonlocal pending_write
        rows.append(result["row"])
        if "trace" in result:
            r = result["row"]
            traces[r["env_id"], r["controller"]] = result["trace"]
            write_atomic(
                _trace_path(out, r["env_id"], r["controller"]),
                lambda p: np.savez(p, **result["trace"]),
            )
        pending_write += 1
        bar.update(1)
        if pending_write >= 10:
            write_csv(out / "episodes.csv", rows, names)
            pending_write = 0

    try:
        if workers == 1:
            for task in tasks:
                collect(_run_task(task))
        else:
            with cf.ProcessPoolExecutor(max_workers=workers) as pool:
                for result in pool.map(_run_task, tasks, chunksize=4):
                    collect(result)
    finally:
        write_csv(out / "episodes.csv", rows, names)


@contextlib.contextmanager
def _counting(bar: Any, total: int, *, done: int, enabled: bool) -> Iterator[Any]:
    """The bar a run's episodes count on: ``bar`` moved past the ``done`` ones and left
    open, or without one the run's own bar of ``total`` episodes, closed at the end."""
    if bar is not None:
        bar.update(done)
        yield bar
        return
    with progress_bar(
        total, unit=" episode", desc="benchmark", enabled=enabled, initial=done
    ) as own:
        yield own
