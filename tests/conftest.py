"""Shared helpers for the wipcart tests."""

from __future__ import annotations

import io

import gymnasium as gym
import numpy as np
import pytest

import wipcart  # noqa: F401 - registers the env ids
from wipcart.baselines import make


def run_episode(env, controller, seed: int, steps: int | None = None):
    """Run ``controller`` on ``env`` from ``reset(seed)``; return obs, infos and actions."""
    obs, info = env.reset(seed=seed)
    controller.reset()
    observations, infos, actions = [obs], [info], []
    n = 0
    while steps is None or n < steps:
        action = controller(obs)
        obs, _, terminated, truncated, info = env.step(action)
        observations.append(obs)
        infos.append(info)
        actions.append(action)
        n += 1
        if terminated or truncated:
            break
    return np.array(observations), infos, np.array(actions)


def record_bars(monkeypatch: pytest.MonkeyPatch) -> list:
    """Every tqdm bar :func:`wipcart.core.progress.progress_bar` makes from now on, in the
    order made, each writing to its own StringIO instead of stderr."""
    tqdm = pytest.importorskip("tqdm")
    made = []

    class Recorded(tqdm.tqdm):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, file=io.StringIO(), **kwargs)
            made.append(self)

    monkeypatch.setattr(tqdm, "tqdm", Recorded)
    return made


@pytest.fixture
def bars(monkeypatch):
    """The progress bars the test makes (:func:`record_bars`)."""
    return record_bars(monkeypatch)


def pytest_collection_modifyitems(config, items):
    """Keep the tests that share a module-scoped fixture on one xdist worker (``--dist
    loadgroup``, set in pyproject.toml), so that each such fixture (a tiny sweep, a
    reproduction, trained agents) is built once per run, not once per worker."""
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        shared = min(
            (
                f"{item.module.__name__}::{name}"
                for name, defs in info.name2fixturedefs.items()
                if defs and defs[-1].scope == "module"
            ),
            default=None,
        )
        if shared:
            item.add_marker(pytest.mark.xdist_group(shared))


@pytest.fixture
def lqr_env():
    """A RampTraverse env with nominal parameters and its plain LQR controller."""
    env = gym.make("wipcart/RampTraverse-v1", randomize=False)
    yield env, make("lqr", env)
    env.close()
