"""Controller specs: the names a benchmark accepts, their labels and fingerprints, and the
policies they build.

A spec is a string: a baseline name (:data:`wipcart.baselines.VARIANTS`), a
pretrained name (``residual_pretrained``, ``pure_rl_pretrained``: the shipped
policy of the env), or the path of a saved model (``model.zip`` or its run
directory, see :mod:`wipcart.agents.policies`). From Python, a ``(name, factory)``
pair also works, ``factory(env) -> policy`` with ``policy(obs) -> action`` (and
optionally ``reset()``); with ``workers > 1`` the factory must be picklable.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym

from wipcart.agents.policies import PRETRAINED, LearnedPolicy, PolicyLoadError, pretrained_path
from wipcart.baselines import VARIANTS
from wipcart.calibration.factory import controller
from wipcart.core.errors import UsageError
from wipcart.core.version import __version__
from wipcart.envs.params import check_split
from wipcart.envs.scenarios import check_env_id

ControllerSpec = str | tuple[str, Callable[[Any], Any]]


class BenchmarkError(UsageError):
    """Bad benchmark input (unknown controller or env id, unreadable model, bad counts)."""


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
    if isinstance(spec, tuple) or spec in VARIANTS:
        return f"wipcart {__version__}"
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
    if isinstance(spec, tuple):
        return spec[1](env)
    if spec in VARIANTS:
        return controller(spec, env)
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


def validate(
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
    check_split(split, BenchmarkError)
    if not controllers:
        raise BenchmarkError("no controllers given; pass --controllers a,b,...")
    names = [controller_name(c) for c in controllers]
    if len(set(names)) != len(names):
        raise BenchmarkError(f"controller names must be unique, got {names}")
    for env_id in env_ids:
        check_env_id(env_id, BenchmarkError)
        env = gym.make(env_id)
        for spec in controllers:
            build_policy(spec, env)  # fails here, before any file is written
        env.close()
