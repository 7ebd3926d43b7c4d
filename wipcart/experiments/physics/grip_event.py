"""The evidence of the convergence study's cause analysis: the grip force around the bump
that loses the cart in PushCartBump's test episode 242, at every physics step.

:func:`record` plays the episode under the paper's controller and keeps, for every MuJoCo
step of a window around the grip's peak, the grip force split into the arms' spring
(``-k (L - L0)``) and damper (``-c dL/dt``) parts and the normal contact force under the
cart's wheels. The env's own step is replaced by the same MuJoCo calls made one physics
step at a time (``mj_step2`` then ``mj_step1``, as the env's step splits ``mj_step``), so
the trajectory is the env's: the record is refused unless it ends in the MuJoCo state
of a plain run of the episode, bit for bit.
:func:`figure` draws every release's record found under the folder.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from wipcart.baselines import make
from wipcart.core.files import json_text, write_text_atomic
from wipcart.envs import model as scene
from wipcart.evaluation.rollout import Trace, episode_seed, rollout
from wipcart.experiments.benchmark.plots import plt, save_figure
from wipcart.experiments.throughput import bench

ENV_ID = "wipcart/PushCartBump-v1"
EPISODE = 242
WINDOW_S = 0.25  # either side of the loss (or of the peak)


class _Recorder:
    """Replaces one Physics' step with the same MuJoCo calls, recording every physics step."""

    def __init__(self, physics: Any) -> None:
        self.physics = physics
        m = physics.model
        self._wheels = {m.geom(name).id for name in scene.CART_WHEELS}
        self.rows: list[tuple[float, float, float, float]] = []
        self._force = np.zeros(6)

    def _wheel_normal_n(self) -> float:
        m, d = self.physics.model, self.physics.data
        total = 0.0
        for i in range(d.ncon):
            c = d.contact[i]
            if c.geom1 in self._wheels or c.geom2 in self._wheels:
                mujoco.mj_contactForce(m, d, i, self._force)
                total += self._force[0]
        return total

    def step(self, torque_nm: float) -> None:
        physics = self.physics
        m, d = physics.model, physics.data
        physics._ctrl[0] = torque_nm
        for _ in range(physics.n_substeps):
            mujoco.mj_step2(m, d)
            # The contact force that moved the state to the one mj_step1 now completes.
            normal = self._wheel_normal_n()
            mujoco.mj_step1(m, d)
            self.rows.append((float(d.time), *physics.grip_parts_n(), normal))


def record_path(out: Path) -> Path:
    """Where :func:`record` writes the installed release's record."""
    return out / f"mujoco-{mujoco.__version__}" / f"grip_episode{EPISODE}.json"


def _play(record: bool) -> tuple[Trace, _Recorder | None, np.ndarray]:
    """Play the episode, with the env's step replaced by a recorder's if ``record``; its
    trace, the recorder and the final MuJoCo state."""
    env = gym.make(ENV_ID, split="test")
    recorder = None
    if record:
        recorder = _Recorder(env.unwrapped.physics)
        env.unwrapped.physics.step = recorder.step
    trace = rollout(env, make("lqr_dob_ff", env), seed=episode_seed(0, ENV_ID, EPISODE))
    physics = env.unwrapped.physics
    return trace, recorder, bench.integration_state(physics.model, physics.data)


def record(out: Path) -> Path:
    """Play the episode on the installed MuJoCo; write its physics-step window as JSON."""
    trace, recorder, final = _play(record=True)
    _, _, plain = _play(record=False)
    if not np.array_equal(final, plain):
        raise RuntimeError("the physics-step record left the env's trajectory; not written")
    state = np.asarray(recorder.rows)
    t = state[:, 0]
    # Around the sample that lost the cart; if none did, around the largest grip force.
    lost = bool(trace["cart_lost"][-1])
    peak = len(t) - 1 if lost else np.argmax(np.abs(state[:, 1:3].sum(1)))
    keep = np.abs(t - t[peak]) <= WINDOW_S
    result = {
        "mujoco": mujoco.__version__,
        "env_id": ENV_ID,
        "episode": EPISODE,
        "end_time_s": float(trace["time_s"][-1]),
        "cart_lost": lost,
        "control_period_s": trace.params["control_period_s"],
        "physics_timestep_s": trace.params["physics_timestep_s"],
        "grip_force_limit_n": trace.params["grip_force_limit_n"],
        "columns": ["time_s", "spring_n", "damper_n", "cart_wheel_normal_n"],
        "rows": state[keep].tolist(),
    }
    path = record_path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json_text(result))
    return path


def figure(out: Path) -> str | None:
    """Grip force (spring, damper, total) and the cart wheels' normal force per release."""
    records = [json.loads(p.read_text()) for p in sorted(out.glob(f"*/grip_episode{EPISODE}.json"))]
    if not records:
        return None
    fig, axes = plt.subplots(2, len(records), figsize=(5.5 * len(records), 6), squeeze=False)
    for col, rec in enumerate(records):
        _panel(axes[:, col], rec)
    step_ms = 1000 * records[0]["physics_timestep_s"]
    fig.suptitle(f"{ENV_ID}, test episode {EPISODE}, lqr_dob_ff: every {step_ms:g} ms physics step")
    return save_figure(fig, out / f"grip_episode{EPISODE}.png")


def _panel(axes: Any, rec: Mapping[str, Any]) -> None:
    t, spring, damper, normal = np.asarray(rec["rows"]).T
    top, bottom = axes
    top.plot(t, spring + damper, color="k", label="grip force")
    top.plot(t, spring, color="tab:blue", label="spring -k(L - L0)")
    top.plot(t, damper, color="tab:orange", label="damper -c dL/dt")
    limit = rec["grip_force_limit_n"]
    top.axhline(-limit, color="tab:red", ls="--", lw=0.8, label=f"limit {limit:g} N")
    top.axhline(limit, color="tab:red", ls="--", lw=0.8)
    # The env's samples: the last physics step of each control period.
    period = rec["control_period_s"]
    sampled = np.isclose(np.mod(t + 1e-9, period), 0.0, atol=1e-6)
    label = f"env samples ({1000 * period:g} ms)"
    top.plot(t[sampled], (spring + damper)[sampled], "ko", ms=3, label=label)
    lost = "lost the cart" if rec["cart_lost"] else "kept the cart"
    top.set_title(f"MuJoCo {rec['mujoco']}: {lost} (episode ends {rec['end_time_s']:.2f} s)")
    top.set_ylabel("N (+ push, - pull)")
    top.legend(fontsize=7)
    bottom.plot(t, normal, color="tab:green")
    bottom.set_ylabel("cart wheels' normal force (N)")
    bottom.set_xlabel("time (s)")
