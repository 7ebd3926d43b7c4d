"""One controller on one env: metrics of a few episodes, a video of the first (``wipcart
evaluate``), and a picture of a scene (``wipcart snapshot``)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from wipcart.envs.scenarios import by_env_id
from wipcart.evaluation.metrics import METRIC_COLUMNS, episode_metrics
from wipcart.evaluation.rollout import episode_seed, rollout
from wipcart.experiments.benchmark.specs import (
    BenchmarkError,
    ControllerSpec,
    build_policy,
    controller_name,
    validate,
)
from wipcart.experiments.benchmark.video import VIDEO_SUFFIXES, Video, filmed_rollout


def evaluate(
    env_id: str,
    controller: ControllerSpec,
    *,
    episodes: int = 1,
    split: str = "test",
    seed: int = 0,
    video: str | Video | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Metrics of ``controller`` on benchmark episodes; optionally a video of the first.

    ``env_kwargs`` go to ``gym.make`` as the benchmark's ``--env-arg`` do; the episodes are
    the benchmark's of the same ``seed`` and split, so episode ``i`` here is its episode
    ``i`` there. ``video`` is a file name (the whole episode, default rate and size) or a
    :class:`~wipcart.experiments.benchmark.video.Video` (a window, a rate, a size); every
    check of it runs before the first episode."""
    env_kwargs = dict(env_kwargs or {})
    validate(
        [env_id], [controller], episodes=episodes, workers=1, split=split, env_kwargs=env_kwargs
    )
    film = Video(video) if isinstance(video, str) else video
    with nullcontext() if film is None else _output_file(film.path, VIDEO_SUFFIXES, "--video"):
        env = gym.make(env_id, **env_kwargs, **(film.render_kwargs() if film else {}))
        dt_s, steps = env.unwrapped.dt, env.unwrapped.episode_steps
        filmed = range(0) if film is None else film.steps(dt_s, steps)
        policy = build_policy(controller, env)
        results = []
        for i in range(episodes):
            s = episode_seed(seed, env_id, i)
            if film is not None and i == 0:
                trace, frames = filmed_rollout(env, policy, s, split, filmed)
                film.write(frames, dt_s, filmed.step)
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
        "seed": seed,
        "env_kwargs": env_kwargs,
        "episodes": results,
        "mean": means,
        "video": None if film is None else film.path,
    }


def summary_line(result: dict[str, Any]) -> str:
    """One line of what :func:`evaluate` found: mean RMS, failures and safety events."""
    eps = result["episodes"]
    rms = float(np.mean([e["rms_tracking_error_m"] for e in eps]))
    failed = sum(int(e["failed"]) for e in eps)
    events = float(np.mean([e["safety_events"] for e in eps]))
    return (
        f"{result['controller']} on {result['env_id']} ({result['split']} split, "
        f"{len(eps)} episode{'s' if len(eps) != 1 else ''}): mean RMS {rms:.3f} m, "
        f"{failed}/{len(eps)} failed, {events:.2f} safety events per episode"
    )


def snapshot(
    env_id: str,
    out: str,
    *,
    controller: ControllerSpec = "lqr_dob_ff",
    time_s: float = 0.0,
    seed: int = 0,
    width: int = 640,
    height: int = 360,
) -> str:
    """Render one PNG of the nominal episode (``randomize=False``, ``seed``) at ``time_s``."""
    import imageio.v2 as imageio

    validate([env_id], [controller], episodes=1, workers=1, split="test")
    length_s = by_env_id(env_id).episode_s
    if not 0.0 <= time_s <= length_s:
        raise BenchmarkError(
            f"--time must lie within the episode, 0 to {length_s:g} s; got {time_s}"
        )
    with _output_file(out, (".png", ".jpg", ".jpeg"), "--out"):  # makes its folder: last
        env = gym.make(
            env_id,
            randomize=False,
            render_mode="rgb_array",
            render_width=width,
            render_height=height,
        )
        policy = build_policy(controller, env)
        obs, _ = env.reset(seed=seed)
        if hasattr(policy, "reset"):
            policy.reset()
        while env.unwrapped.physics.time_s < time_s - 1e-9:
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            if terminated or truncated:
                break
        imageio.imwrite(out, env.render())
        env.close()
    return out


@contextmanager
def _output_file(path: str, suffixes: tuple[str, ...], flag: str) -> Iterator[None]:
    """Refuse, before any episode runs, a file that could not be written after it; make its
    folder now, and remove the folders made here if the run then fails (a failed render
    would otherwise leave them empty)."""
    if Path(path).suffix.lower() not in suffixes:
        names = f"{', '.join(suffixes[:-1])} or {suffixes[-1]}"
        raise BenchmarkError(f"{flag} must end in {names}, got {path!r}")
    if Path(path).is_dir():
        raise BenchmarkError(
            f"{flag} {path} is a folder; name a file in it, e.g. {path}/a{suffixes[0]}"
        )
    parent = Path(path).parent
    made = [d for d in (parent, *parent.parents) if not d.exists()]  # deepest first
    parent.mkdir(parents=True, exist_ok=True)  # OSError now if it cannot be made
    try:
        yield
    except BaseException:
        for folder in made:
            if any(folder.iterdir()):
                break
            folder.rmdir()
        raise
