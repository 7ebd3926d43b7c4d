"""Throughput of the batched env (:class:`~wipcart.envs.vector.WipCartVectorEnv`) against
the same worlds run the other ways, in one run on the same cores.

``num_envs`` worlds of one id, seeds ``seed`` to ``seed + num_envs - 1``, under the
bench's balancing feedback (:func:`~wipcart.experiments.throughput.bench.env_rate`'s
arithmetic, over the worlds), stepped by:

- ``bare``: a bare MuJoCo loop per world, replaying that world's episodes (its seed's, as
  the single env runs them; :func:`~wipcart.experiments.throughput.bench.replay`'s calls);
- ``single``: one ``gym.make(id)``, the worlds one after the other (its seed's episodes);
- ``sync`` and ``async``: Gymnasium's ``SyncVectorEnv`` and ``AsyncVectorEnv`` of
  ``gym.make(id)``;
- ``batched_1``, ``batched_2``: the batched env at 1 and 2 threads;

and Gymnasium's ``InvertedPendulum-v5`` as the outside anchor. The loops alternate in
rounds (each runs a chunk of steps, then the next), so that all see the same drift of a
shared machine's load. Rates are world steps per second (for ``single`` and the anchor,
env steps per second); a vector env's reset steps (``NEXT_STEP``: a world that resets
does not step) count as steps, as Gymnasium counts them.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from wipcart.core import observation as names
from wipcart.core.errors import UsageError
from wipcart.experiments.benchmark.plots import plt, save_figure
from wipcart.experiments.throughput import bench

VECTOR_IDS = ("wipcart/PushCartRamp-v2", "wipcart/PushCartBump-v2")
LOOPS = ("bare", "single", "sync", "async", "batched_1", "batched_2")
Advance = Callable[[int], float]  # steps n more times, returns the seconds taken


def feedback(params: dict[str, float]) -> Callable[[np.ndarray], np.ndarray]:
    """The bench's balancing feedback over worlds: observations ``(N, 9)`` to actions
    ``(N, 1)`` (float32), each world's as :func:`bench.env_rate
    <wipcart.experiments.throughput.bench.env_rate>` computes it in Python floats."""
    f1, f2, f3, f4 = bench._feedback_gains(params)

    def policy(obs: np.ndarray) -> np.ndarray:
        o = obs.astype(np.float64)
        u = (
            f1 * o[:, names.PITCH]
            + f2 * (o[:, names.WHEEL_ANGLE] - o[:, names.REF_WHEEL_ANGLE])
            + f3 * o[:, names.PITCH_RATE]
            + f4 * (o[:, names.WHEEL_RATE] - o[:, names.REF_WHEEL_RATE])
        )
        return u.astype(np.float32)[:, None]

    return policy


def vector_loop(env: Any, policy: Callable[[np.ndarray], np.ndarray], seed: int) -> Advance:
    """A vector env under ``policy``, reset with ``seed``, as an :data:`Advance`."""
    obs = [env.reset(seed=seed)[0]]

    def advance(n: int) -> float:
        o = obs[0]
        start = time.perf_counter()
        for _ in range(n):
            o = env.step(policy(o))[0]
        elapsed = time.perf_counter() - start
        obs[0] = o
        return elapsed

    return advance


class Replays:
    """Each world's recorded episodes (:class:`bench.Episode
    <wipcart.experiments.throughput.bench.Episode>`), replayed by a bare MuJoCo loop a
    chunk of steps per world at a time; :attr:`identical` is whether every episode replayed
    to its end ended in its recorded state bit for bit."""

    def __init__(self, worlds: list[list[bench.Episode]]) -> None:
        self._worlds = [list(episodes) for episodes in worlds]
        self._at = [self._start(w) for w in range(len(worlds))]
        self.identical = True

    def _start(self, w: int) -> tuple[mujoco.MjModel, mujoco.MjData, bench.Plan, int]:
        """World ``w``'s next episode, set up off the clock: model, data, the plan of its
        steps (:func:`bench.plan_of <wipcart.experiments.throughput.bench.plan_of>`), the
        step reached."""
        episode = self._worlds[w][0]
        return *bench.start_replay(episode), bench.plan_of(episode), 0

    def advance(self, n: int) -> float:
        """Seconds of the MuJoCo calls of ``n`` more steps of every world."""
        elapsed = 0.0
        for w in range(len(self._worlds)):
            done = 0
            while done < n:
                ran, seconds = self._run(w, n - done)
                done, elapsed = done + ran, elapsed + seconds
        return elapsed

    def _run(self, w: int, n: int) -> tuple[int, float]:
        """Up to ``n`` steps of world ``w``'s current episode; moves to the next at its end."""
        model, data, plan, k = self._at[w]
        episode = self._worlds[w][0]
        chunk = plan[k : k + n]
        seconds = bench.run_plan(model, data, chunk, episode.n_substeps)
        k += len(chunk)
        if k < len(plan):
            self._at[w] = model, data, plan, k
        else:
            ended = bench.integration_state(model, data)
            self.identical &= bool(np.array_equal(ended, episode.final_state))
            self._worlds[w].pop(0)
            if not self._worlds[w]:
                raise UsageError("the bare loop ran out of recorded steps; record more")
            self._at[w] = self._start(w)
        return len(chunk), seconds


def single_loop(env_id: str, num_envs: int, seed: int) -> Advance:
    """``gym.make(env_id)`` under the feedback in Python floats (as :func:`bench.env_rate
    <wipcart.experiments.throughput.bench.env_rate>` runs it), the worlds' seeds one after
    the other, each its share of a chunk (its state kept between chunks)."""
    envs = [gym.make(env_id) for _ in range(num_envs)]
    f1, f2, f3, f4 = bench._feedback_gains(envs[0].unwrapped.nominal_params)
    obs = [env.reset(seed=seed + k)[0] for k, env in enumerate(envs)]
    action = np.zeros(1, dtype=np.float32)
    p, w, rw, pr, wr, rwr = (
        names.PITCH,
        names.WHEEL_ANGLE,
        names.REF_WHEEL_ANGLE,
        names.PITCH_RATE,
        names.WHEEL_RATE,
        names.REF_WHEEL_RATE,
    )

    def advance(n: int) -> float:
        start = time.perf_counter()
        for k, env in enumerate(envs):
            o = obs[k]
            for _ in range(max(1, n // num_envs)):
                x = o.tolist()
                action[0] = f1 * x[p] + f2 * (x[w] - x[rw]) + f3 * x[pr] + f4 * (x[wr] - x[rwr])
                o, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    o = env.reset()[0]
            obs[k] = o
        return time.perf_counter() - start

    return advance


def _loops(env_id: str, num_envs: int, seed: int, steps: int) -> tuple[dict[str, Advance], Any]:
    """Every loop of the comparison (the module docstring), ready to advance."""
    record = [bench.env_rate(env_id, steps + 2, seed + k, record=True) for k in range(num_envs)]
    for _, env, _ in record:
        env.close()
    replays = Replays([episodes for _, _, episodes in record])
    loops: dict[str, Advance] = {"bare": replays.advance}
    loops["single"] = single_loop(env_id, num_envs, seed)
    envs = {
        "sync": gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync"),
        "async": gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="async"),
        "batched_1": gym.make_vec(env_id, num_envs=num_envs, num_threads=1),
        "batched_2": gym.make_vec(env_id, num_envs=num_envs, num_threads=2),
    }
    policy = feedback(envs["batched_1"].unwrapped.worlds[0].nominal_params)
    for name, env in envs.items():
        loops[name] = vector_loop(env, policy, seed)
    reference = bench.reference_loop()
    if reference is not None:
        loops[bench.REFERENCE_ID] = reference
    return loops, (replays, envs)


def measure(
    env_id: str, num_envs: int = 16, steps: int = 1000, rounds: int = 10, seed: int = 0
) -> dict[str, Any]:
    """The rates of every loop on ``env_id`` (``steps`` per world, in ``rounds`` chunks)
    and the ratios the batched env is judged by."""
    if num_envs < 1 or steps < rounds or rounds < 1:
        raise UsageError(
            f"need num_envs >= 1 and steps >= rounds >= 1, got {num_envs}, {steps}, {rounds}"
        )
    loops, (replays, envs) = _loops(env_id, num_envs, seed, steps)
    chunk = steps // rounds
    seconds = dict.fromkeys(loops, 0.0)
    for _ in range(rounds):
        for name, advance in loops.items():
            seconds[name] += advance(chunk)
    for env in envs.values():
        env.close()
    if not replays.identical:
        raise RuntimeError(f"the bare replay of {env_id} left its recorded episodes")
    done = chunk * rounds
    singles = max(1, chunk // num_envs) * num_envs * rounds
    rates = {name: done * num_envs / s for name, s in seconds.items()}
    rates["single"] = singles / seconds["single"]
    if bench.REFERENCE_ID in rates:
        rates[bench.REFERENCE_ID] = done / seconds[bench.REFERENCE_ID]
    fastest_gym = max(rates["sync"], rates["async"])
    return {
        "num_envs": num_envs,
        "steps_per_world": done,
        "world_steps_per_s": {k: round(v, 1) for k, v in rates.items()},
        "batched_1_to_bare": round(rates["batched_1"] / rates["bare"], 3),
        "batched_2_to_batched_1": round(rates["batched_2"] / rates["batched_1"], 3),
        "batched_2_to_faster_of_sync_async": round(rates["batched_2"] / fastest_gym, 3),
        "batched_1_to_faster_of_sync_async": round(rates["batched_1"] / fastest_gym, 3),
    }


def run(
    env_ids: tuple[str, ...] = VECTOR_IDS, num_envs: int = 16, steps: int = 1000, rounds: int = 10
) -> dict[str, Any]:
    """:func:`measure` on each id; the JSON-ready report, with the machine's load average
    (1 min) before and after, which says how far the rates speak for free cores."""
    load_before = os.getloadavg()[0]
    envs = {env_id: measure(env_id, num_envs, steps, rounds) for env_id in env_ids}
    return {
        "envs": envs,
        "machine": {
            "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(),
            "load_average_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
            "mujoco": mujoco.__version__,
            "gymnasium": gym.__version__,
        },
    }


# The loops in the figure's order, with the labels a reader knows them by.
_LABELS = {
    "bare": "bare mj_step",
    "single": "single env",
    "sync": "SyncVectorEnv",
    "async": "AsyncVectorEnv",
    "batched_1": "batched, 1 thread",
    "batched_2": "batched, 2 threads",
    bench.REFERENCE_ID: bench.REFERENCE_ID,
}


def figure(report: Mapping[str, Any], path: str | os.PathLike[str]) -> str:
    """Draw :func:`run`'s ``report`` to ``path`` (PNG): world steps per second of every loop,
    a group of bars per id, each bar labelled with its rate; returns the file name."""
    envs = report["envs"]
    loops = [k for k in _LABELS if all(k in e["world_steps_per_s"] for e in envs.values())]
    fig, ax = plt.subplots(figsize=(7.5, 0.9 + 0.45 * len(loops) * len(envs)))
    ticks, labels = [], []
    for g, (env_id, e) in enumerate(envs.items()):
        for i, loop in enumerate(loops):
            y = g * (len(loops) + 1) + i
            rate = e["world_steps_per_s"][loop]
            ax.barh(y, rate, color=f"C{i}")
            ax.text(rate, y, f" {rate:,.0f}", va="center", fontsize=7)
            ticks.append(y)
            labels.append(f"{env_id.split('/')[-1]}: {_LABELS[loop]}")
    ax.set_yticks(ticks, labels, fontsize=7)
    ax.invert_yaxis()
    load = report["machine"]["load_average_1min"]
    n = next(iter(envs.values()))["num_envs"]
    ax.set(
        xlabel="world steps per second (env steps for the single env and the anchor)",
        title=f"{n} worlds, {report['machine']['cpus']} CPUs, load {load[0]} -> {load[1]}",
    )
    ax.grid(alpha=0.3, axis="x")
    return save_figure(fig, Path(path))
