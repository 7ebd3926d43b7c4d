"""Paired evaluation of controllers on wipcart scenarios (``wipcart benchmark``, ``evaluate``).

Pairing: episode ``i`` of env ``E`` uses the seed
``SeedSequence([seed, crc32(E), i])`` for every controller, and the env draws
all of an episode's randomness (cart parameters, bump schedule) from that
seed, so controllers face identical episodes. Episode results depend on
nothing else, so they are the same whichever worker runs them and in
whatever order; ``episodes.csv`` is written sorted, atomically, after every
finished batch, and a re-run of the same command skips what is there.

Controllers are given as strings: a baseline name (:data:`wipcart.baselines.VARIANTS`),
``residual_pretrained`` (the shipped residual of the env), or the path of a
saved model (``model.zip`` or its run directory, see
:mod:`wipcart.agents.policies`). From Python, a ``(name, factory)`` pair also
works, ``factory(env) -> policy`` with ``policy(obs) -> action`` (and
optionally ``reset()``); with ``workers > 1`` the factory must be picklable.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import hashlib
import io
import json
import math
import os
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import wipcart
from wipcart.agents.policies import PRETRAINED
from wipcart.baselines import VARIANTS, make
from wipcart.envs.params import SPLITS
from wipcart.errors import UsageError
from wipcart.experiments import plots, stats
from wipcart.experiments.metrics import METRIC_COLUMNS, episode_metrics
from wipcart.experiments.rollout import rollout
from wipcart.files import json_default, write_atomic, write_text_atomic

REFERENCE_CONTROLLER = "lqr_dob_ff"
ID_COLUMNS = ("controller", "env_id", "episode", "seed")
SUMMARY_METRICS = (
    "rms_tracking_error_m",
    "max_tracking_error_m",
    "final_tracking_error_m",
    "safety_events",
    "fell",
    "energy_n2m2s",
)
VIDEO_FRAME_EVERY = 4
TRACE_EPISODES = 1  # example trajectories kept per controller and env (episode 0)
TEXT_COLUMNS = frozenset({"controller", "env_id", "bump_schedule"})
INT_COLUMNS = frozenset(
    {
        "episode",
        "seed",
        "fell",
        "safety_events",
        "tilt_margin_entries",
        "cart_lost",
        "physics_error",
        "bumps",
        "collisions_detected",
        "collisions_missed",
        "false_alarms",
        "episode_steps",
    }
)

ControllerSpec = str | tuple[str, Callable[[Any], Any]]


class BenchmarkError(UsageError):
    """Bad benchmark input (unknown controller or env id, unreadable model, bad counts)."""


def episode_seed(seed: int, env_id: str, episode: int) -> int:
    """The seed of ``episode`` of ``env_id``, shared by every controller."""
    state = np.random.SeedSequence([seed, zlib.crc32(env_id.encode()), episode]).generate_state(1)
    return int(state[0])


def controller_name(spec: ControllerSpec) -> str:
    """The label of a controller in result files."""
    if isinstance(spec, tuple):
        return spec[0]
    if spec in VARIANTS or spec in PRETRAINED:
        return spec
    p = Path(spec)
    return p.parent.name if p.name == "model.zip" else p.stem if p.suffix == ".zip" else p.name


def fingerprint(spec: ControllerSpec, env_ids: Sequence[str]) -> str:
    """What identifies a controller's behaviour: its model files' hash for a learned one."""
    from wipcart.agents.policies import pretrained_path

    if isinstance(spec, tuple) or spec in VARIANTS:
        return f"wipcart {wipcart.__version__}"
    if spec in PRETRAINED:
        paths = [pretrained_path(env_id, spec) for env_id in env_ids]
    else:
        paths = [Path(spec) / "model.zip" if Path(spec).is_dir() else Path(spec)]
    digest = hashlib.sha256()
    for path in paths:
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def build_policy(spec: ControllerSpec, env: Any) -> Any:
    """A policy for ``env`` from a controller spec; BenchmarkError if it cannot be built."""
    from wipcart.agents.policies import LearnedPolicy, PolicyLoadError, pretrained_path

    if isinstance(spec, tuple):
        return spec[1](env)
    if spec in VARIANTS:
        return make(spec, env)
    try:
        if spec in PRETRAINED:
            return LearnedPolicy.load(pretrained_path(env.spec.id, spec), env)
        if spec.endswith(".zip") or Path(spec).is_dir() or os.sep in spec:
            return LearnedPolicy.load(spec, env)
    except PolicyLoadError as err:
        raise BenchmarkError(str(err)) from err
    except ImportError as err:
        raise BenchmarkError(
            f"loading {spec} needs the training extra: pip install 'wipcart[train]' ({err})"
        ) from err
    raise BenchmarkError(
        f"unknown controller {spec!r}; use one of {sorted(VARIANTS)}, one of "
        f"{sorted(PRETRAINED)}, or the path of a model.zip saved by `wipcart train`"
    )


def _validate(
    env_ids: Sequence[str],
    controllers: Sequence[ControllerSpec],
    episodes: int,
    workers: int,
    split: str,
) -> None:
    if episodes < 1:
        raise BenchmarkError(f"--episodes must be >= 1, got {episodes}")
    if workers < 1:
        raise BenchmarkError(f"--workers must be >= 1, got {workers}")
    if split not in SPLITS:
        raise BenchmarkError(f"--split must be one of {sorted(SPLITS)}, got {split!r}")
    if not controllers:
        raise BenchmarkError("no controllers given; pass --controllers a,b,...")
    names = [controller_name(c) for c in controllers]
    if len(set(names)) != len(names):
        raise BenchmarkError(f"controller names must be unique, got {names}")
    for env_id in env_ids:
        if env_id not in wipcart.ENV_IDS:
            raise BenchmarkError(
                f"unknown env id {env_id!r}; valid ids are {list(wipcart.ENV_IDS)}"
            )
        env = gym.make(env_id)
        for spec in controllers:
            build_policy(spec, env)  # fails here, before any file is written
        env.close()


# ---------------------------------------------------------------- workers
_CACHE: dict[tuple[str, str], tuple[Any, Any]] = {}


def _run_task(task: tuple[ControllerSpec, str, int, int, str, bool]) -> dict[str, Any]:
    spec, env_id, episode, seed, split, keep_trace = task
    key = (controller_name(spec), env_id)
    if key not in _CACHE:
        env = gym.make(env_id)
        _CACHE[key] = (env, build_policy(spec, env))
    env, policy = _CACHE[key]
    trace = rollout(env, policy, seed=seed, options={"split": split})
    row: dict[str, Any] = {
        "controller": key[0],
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
        out["trace"] = {
            k: trace[k]
            for k in (
                "time_s",
                "x",
                "x_ref",
                "tracking_error",
                "pitch_rad",
                "torque_nm",
                "grip_force_n",
            )
        }
    return out


# ---------------------------------------------------------------- files
def _fmt(value: Any) -> str:
    # repr round-trips a float exactly, so a resumed file equals an uninterrupted one.
    if isinstance(value, (bool, np.bool_)):
        return str(int(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def _write_csv(path: Path, rows: list[dict[str, Any]], order: list[str]) -> None:
    rank = {name: i for i, name in enumerate(order)}
    # Rows of controllers not in this run stay in the file, after this run's ones.
    rows = sorted(
        rows,
        key=lambda r: (
            r["env_id"],
            rank.get(r["controller"], len(rank)),
            r["controller"],
            int(r["episode"]),
        ),
    )
    columns = [*ID_COLUMNS, *METRIC_COLUMNS]
    extra = sorted({k for r in rows for k in r} - set(columns))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns + extra)
    for r in rows:
        w.writerow([_fmt(r.get(k, "")) for k in columns + extra])
    write_text_atomic(path, buf.getvalue())


def _read_csv(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            if k in TEXT_COLUMNS:
                continue
            r[k] = int(v) if k in INT_COLUMNS else float(v)
    return rows


# ---------------------------------------------------------------- main entry
def benchmark(
    env_ids: Sequence[str],
    controllers: Sequence[ControllerSpec],
    episodes: int = 100,
    split: str = "test",
    out_dir: str | os.PathLike[str] = "benchmark",
    workers: int = 2,
    seed: int = 0,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume) the paired benchmark; write the result files; return the summary."""
    env_ids = list(env_ids)
    controllers = list(controllers)
    _validate(env_ids, controllers, episodes, workers, split)
    names = [controller_name(c) for c in controllers]
    out = Path(out_dir)
    settings = {
        "env_ids": env_ids,
        "controllers": names,
        "episodes": episodes,
        "split": split,
        "seed": seed,
        "wipcart_version": wipcart.__version__,
        "fingerprints": {
            n: fingerprint(c, env_ids) for n, c in zip(names, controllers, strict=True)
        },
    }
    settings_path = out / "benchmark.json"
    if settings_path.exists():
        old = json.loads(settings_path.read_text())
        keys = ("env_ids", "split", "seed", "wipcart_version")
        if {k: old.get(k) for k in keys} != {k: settings[k] for k in keys}:
            raise BenchmarkError(
                f"{out} holds a benchmark with other settings "
                f"({ {k: old.get(k) for k in keys} }); choose another --out"
            )
        changed = [
            n
            for n, f in settings["fingerprints"].items()
            if old.get("fingerprints", {}).get(n, f) != f
        ]
        if changed:
            raise BenchmarkError(
                f"{out} holds results of an earlier version of {changed} (the model file "
                "changed); choose another --out or rename the controller"
            )
        settings["fingerprints"] = {**old.get("fingerprints", {}), **settings["fingerprints"]}
    out.mkdir(parents=True, exist_ok=True)
    (out / "traces").mkdir(exist_ok=True)
    write_text_atomic(settings_path, json.dumps(settings, indent=2))

    csv_path = out / "episodes.csv"
    rows = _read_csv(csv_path)
    done = {(r["controller"], r["env_id"], int(r["episode"])) for r in rows}
    tasks = [
        (spec, env_id, i, episode_seed(seed, env_id, i), split, i < TRACE_EPISODES)
        for env_id in env_ids
        for spec, name in zip(controllers, names, strict=True)
        for i in range(episodes)
        if (name, env_id, i) not in done
    ]
    _run(tasks, rows, out, names, workers, progress)
    wanted = [r for r in rows if r["controller"] in names and int(r["episode"]) < episodes]
    summary = summarize(wanted, names, env_ids)
    summary["settings"] = settings
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=2, default=json_default))
    summary["markdown"] = summary_markdown(summary)
    write_text_atomic(out / "summary.md", summary["markdown"])
    summary["figures"] = plots.benchmark_figures(out, wanted, names, env_ids)
    return summary


def _run(
    tasks: list,
    rows: list[dict[str, Any]],
    out: Path,
    names: list[str],
    workers: int,
    progress: bool,
) -> None:
    if not tasks:
        return
    bar = _progress(len(tasks), progress)
    pending_write = 0

    def collect(result: dict[str, Any]) -> None:
        nonlocal pending_write
        rows.append(result["row"])
        if "trace" in result:
            r = result["row"]
            write_atomic(
                out / "traces" / f"{r['env_id'].split('/')[1]}__{r['controller']}.npz",
                lambda p: np.savez(p, **result["trace"]),
            )
        pending_write += 1
        bar.update(1)
        if pending_write >= 10:
            _write_csv(out / "episodes.csv", rows, names)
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
        _write_csv(out / "episodes.csv", rows, names)
        bar.close()


def _progress(total: int, enabled: bool) -> Any:
    try:
        from tqdm import tqdm
    except ImportError:  # the progress bar comes with the train extra
        enabled = False
    if enabled:
        return tqdm(total=total, unit="episode", desc="benchmark")

    class _Silent:
        def update(self, n: int) -> None:
            pass

        def close(self) -> None:
            pass

    return _Silent()


# ---------------------------------------------------------------- statistics
def summarize(rows: list[dict[str, Any]], names: list[str], env_ids: list[str]) -> dict[str, Any]:
    """Mean and IQM with 95 % bootstrap CIs per controller, and paired comparisons."""
    reference = REFERENCE_CONTROLLER if REFERENCE_CONTROLLER in names else names[0]
    result: dict[str, Any] = {"reference_controller": reference, "envs": {}}
    for env_id in env_ids:
        by_ctrl = {
            n: sorted(
                (r for r in rows if r["env_id"] == env_id and r["controller"] == n),
                key=lambda r: int(r["episode"]),
            )
            for n in names
        }
        env_res: dict[str, Any] = {"controllers": {}, "comparisons": {}}
        for n, rs in by_ctrl.items():
            env_res["controllers"][n] = {
                m: stats.summarize([float(r[m]) for r in rs]) for m in SUMMARY_METRICS
            }
            env_res["controllers"][n]["episodes"] = len(rs)
        ref_rows = by_ctrl[reference]
        for n, rs in by_ctrl.items():
            if n == reference or len(rs) != len(ref_rows):
                continue
            env_res["comparisons"][n] = {
                m: stats.compare([float(r[m]) for r in rs], [float(r[m]) for r in ref_rows])
                for m in ("rms_tracking_error_m", "final_tracking_error_m", "safety_events")
            }
        result["envs"][env_id] = env_res
    return result


def summary_markdown(summary: dict[str, Any]) -> str:
    """A table per env: mean [95 % CI] and IQM per controller, and the paired comparison."""
    ref = summary["reference_controller"]
    s = summary["settings"]
    lines = [
        f"Benchmark: {s['episodes']} paired episodes per controller, split `{s['split']}`, "
        f"seed {s['seed']}. Mean [95 % bootstrap CI]; IQM = interquartile mean. "
        f"Comparisons are paired against `{ref}` (lower is better).",
    ]
    for env_id, env_res in summary["envs"].items():
        lines += [
            "",
            f"### {env_id}",
            "",
            "| controller | RMS error [m] | IQM RMS [m] | final error [m] | max error [m] "
            "| falls | safety events / ep | Δ RMS vs ref [m] | P(better than ref) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for name, res in env_res["controllers"].items():
            rms = res["rms_tracking_error_m"]
            cmp_ = env_res["comparisons"].get(name, {}).get("rms_tracking_error_m")
            delta = (
                f"{cmp_['mean_difference']:+.3f} [{cmp_['difference_ci_low']:+.3f}, "
                f"{cmp_['difference_ci_high']:+.3f}]"
                if cmp_
                else "reference"
                if name == ref
                else "-"
            )
            poi = f"{cmp_['probability_of_improvement']:.2f}" if cmp_ else "-"
            lines.append(
                f"| `{name}` | {_ci(rms)} | {rms['iqm']:.3f} | "
                f"{_ci(res['final_tracking_error_m'])} | {_ci(res['max_tracking_error_m'])} | "
                f"{round(res['fell']['mean'] * res['episodes'])}/{res['episodes']} | "
                f"{res['safety_events']['mean']:.2f} | {delta} | {poi} |"
            )
    return "\n".join(lines) + "\n"


def _ci(s: dict[str, float]) -> str:
    return f"{s['mean']:.3f} [{s['mean_ci_low']:.3f}, {s['mean_ci_high']:.3f}]"


# ---------------------------------------------------------------- evaluate
def evaluate(
    env_id: str,
    controller: ControllerSpec,
    episodes: int = 1,
    split: str = "test",
    seed: int = 0,
    video: str | None = None,
) -> dict[str, Any]:
    """Metrics of ``controller`` on benchmark episodes; optionally a video of the first."""
    _validate([env_id], [controller], episodes, 1, split)
    if video is not None and Path(video).suffix.lower() not in (".mp4", ".gif"):
        raise BenchmarkError(f"--video must end in .mp4 or .gif, got {video!r}")
    env = (
        gym.make(env_id, render_mode="rgb_array", render_width=480, render_height=270)
        if video
        else gym.make(env_id)
    )
    policy = build_policy(controller, env)
    results = []
    for i in range(episodes):
        s = episode_seed(seed, env_id, i)
        frames: list[np.ndarray] = []
        if video is not None and i == 0:
            trace = _rollout_with_frames(env, policy, s, split, frames)
            _write_video(video, frames, fps=env.metadata["render_fps"] // VIDEO_FRAME_EVERY)
        else:
            trace = rollout(env, policy, seed=s, options={"split": split})
        results.append({"episode": i, "seed": s, **episode_metrics(trace)})
    env.close()
    means = {
        k: float(np.mean([r[k] for r in results]))
        for k in METRIC_COLUMNS
        if all(math.isfinite(r[k]) for r in results)
    }
    return {
        "env_id": env_id,
        "controller": controller_name(controller),
        "split": split,
        "episodes": results,
        "mean": means,
        "video": video,
    }


def snapshot(
    env_id: str,
    out: str,
    controller: ControllerSpec = "lqr_dob_ff_exact",
    time_s: float = 0.0,
    seed: int = 0,
    width: int = 640,
    height: int = 360,
) -> str:
    """Render one PNG of the nominal episode (``randomize=False``, ``seed``) at ``time_s``."""
    import imageio.v2 as imageio

    _validate([env_id], [controller], 1, 1, "test")
    env = gym.make(
        env_id, randomize=False, render_mode="rgb_array", render_width=width, render_height=height
    )
    policy = build_policy(controller, env)
    obs, _ = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    while env.unwrapped.physics.time_s < time_s - 1e-9:
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        if terminated or truncated:
            break
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(out, env.render())
    env.close()
    return out


def _rollout_with_frames(
    env: Any, policy: Any, seed: int, split: str, frames: list[np.ndarray]
) -> Any:
    """A rollout that also renders every VIDEO_FRAME_EVERY-th step (25 fps at 10 ms)."""

    class Recorder:
        def __init__(self) -> None:
            self.k = 0
            self.signals = getattr(policy, "signals", {})

        def reset(self) -> None:
            if hasattr(policy, "reset"):
                policy.reset()

        def __call__(self, obs: np.ndarray) -> np.ndarray:
            if self.k % VIDEO_FRAME_EVERY == 0:
                frames.append(env.render())
            self.k += 1
            action = policy(obs)
            self.signals = getattr(policy, "signals", {})
            return action

    recorder = Recorder()
    return rollout(env, recorder, seed=seed, options={"split": split})


def _write_video(path: str, frames: list[np.ndarray], fps: int) -> None:
    import imageio.v2 as imageio

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if path.lower().endswith(".gif"):
        imageio.mimsave(path, frames[::2], duration=2.0 / fps, loop=0)
    else:
        try:
            imageio.mimsave(path, frames, fps=fps, macro_block_size=8)
        except (ImportError, ValueError, RuntimeError) as err:
            raise BenchmarkError(
                f"writing {path} needs an ffmpeg backend (pip install imageio-ffmpeg), or use .gif"
                f" ({err})"
            ) from err
