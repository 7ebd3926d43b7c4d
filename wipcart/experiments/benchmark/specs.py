"""Controller specs: the names a benchmark accepts, their labels and fingerprints, and the
policies they build.

A spec is a string: a baseline name (:data:`wipcart.baselines.VARIANTS`), a
pretrained name (:data:`wipcart.agents.policies.PRETRAINED`: the shipped
policy of the env), the path of a saved model (``model.zip`` or its run
directory, see :mod:`wipcart.agents.policies`), or a controller of your own
(``module:make``, ``file.py:make`` or a registered name, :mod:`wipcart.agents.external`).
From Python,
a ``(name, factory)``
pair also works, ``factory(env) -> policy`` with ``policy(obs) -> action`` (and
optionally ``reset()``); with ``workers > 1`` the factory must be picklable.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import os
import pickle
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym

from wipcart.agents import external
from wipcart.agents.policies import (
    PRETRAINED,
    LearnedPolicy,
    PolicyLoadError,
    pretrained_path,
    read_manifest,
)
from wipcart.baselines import VARIANTS
from wipcart.calibration.factory import controller
from wipcart.core.checks import env_error_text
from wipcart.core.errors import UsageError, install_hint
from wipcart.envs.params import check_split
from wipcart.envs.scenarios import check_env_id

ControllerSpec = str | tuple[str, Callable[[Any], Any]]


class BenchmarkError(UsageError):
    """Bad benchmark input (unknown controller or env id, unreadable model, bad counts)."""


def split_label(spec: str) -> tuple[str | None, str]:
    """``"LABEL=PATH"`` -> ``(LABEL, PATH)``; any other spec -> ``(None, spec)``. The label
    names a saved model in result files, e.g. one of several training seeds' ``model.zip``
    (each is called after its run folder otherwise, and seeds' folders share a name)."""
    label, sep, target = spec.partition("=")
    if sep and label and target and not set(label) & {"/", os.sep}:
        return label, target
    return None, spec


def controller_name(spec: ControllerSpec) -> str:
    """The label of a controller in result files."""
    if isinstance(spec, tuple):
        return spec[0]
    label, spec = split_label(spec)
    if label is not None:
        return label
    if spec in VARIANTS or spec in PRETRAINED:
        return spec
    if _is_external(spec):
        return external.label(spec)
    p = Path(spec)
    return p.parent.name if p.name == "model.zip" else p.stem if p.suffix == ".zip" else p.name


# What decides an episode's result: the packages below the harness and the shipped data.
EPISODE_PACKAGES = ("core", "envs", "baselines", "evaluation", "calibration", "agents")


@functools.cache
def source_digest() -> str:
    """Hash of the source that decides an episode's result (:data:`EPISODE_PACKAGES`, the
    shipped calibration data and configs; not the pretrained models, which learned specs hash
    themselves, nor reports and plots): changed code never reuses results."""
    root = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    for package in EPISODE_PACKAGES:
        for path in sorted((root / package).rglob("*")):
            parts = set(path.relative_to(root).parts)
            if (
                path.suffix in (".py", ".json", ".yaml")
                and not {"__pycache__", "pretrained"} & parts
            ):
                digest.update(str(path.relative_to(root)).encode())
                digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _callable_bytes(factory: Callable[[Any], Any]) -> bytes:
    """What identifies a factory across processes: its pickle (a function by its module and
    name, a partial with its arguments) and its code; never a memory address."""
    parts = []
    try:
        parts.append(pickle.dumps(factory))
    except (pickle.PicklingError, TypeError, AttributeError):
        pass  # a lambda or closure: its module, name and code below identify it
    inner = factory
    while isinstance(inner, functools.partial):
        inner = inner.func
    code = getattr(inner, "__code__", None)
    parts.append(
        f"{getattr(inner, '__module__', '')}.{getattr(inner, '__qualname__', '')}".encode()
    )
    if code is not None:  # the same name with other code is another factory
        parts += [code.co_code, repr(_constants(code)).encode()]
    else:  # a class: its source stands for its methods' code
        try:
            parts.append(inspect.getsource(inner).encode())
        except (OSError, TypeError):
            pass
    return b"\0".join(parts)


def _constants(code: Any) -> tuple:
    # Nested code objects print with their address: describe them by their own content.
    return tuple(
        (c.co_name, c.co_code, _constants(c)) if hasattr(c, "co_code") else c
        for c in code.co_consts
    )


def fingerprint(spec: ControllerSpec, env_ids: Sequence[str]) -> str:
    """What identifies a controller's behaviour: its whole spec (name; factory and arguments;
    model, statistics and manifest files of a learned one) and wipcart's source."""
    digest = hashlib.sha256(source_digest().encode())
    digest.update(controller_name(spec).encode())
    if isinstance(spec, tuple):
        digest.update(_callable_bytes(spec[1]))
    elif _is_external(spec := split_label(spec)[1]):
        digest.update(_callable_bytes(external.load_factory(spec)))
    elif spec not in VARIANTS:
        if spec in PRETRAINED:
            models = [pretrained_path(env_id, spec) for env_id in env_ids]
        else:
            models = [Path(spec) / "model.zip" if Path(spec).is_dir() else Path(spec)]
        for model in models:
            for path in (model, model.parent / "vecnormalize.pkl", model.parent / "manifest.json"):
                if path.exists():
                    digest.update(path.read_bytes())
            digest.update(_base_bytes(model))
    return digest.hexdigest()[:16]


def _base_bytes(model: Path) -> bytes:
    """The code of a saved policy's base of your own (its manifest names it by spec, not by
    content): the same policy on an edited base is another controller. Empty for a baseline
    of wipcart's, whose code :func:`source_digest` covers, and for an unreadable policy,
    which building it reports."""
    try:
        base = read_manifest(model)[1]["base"]
    except PolicyLoadError:
        return b""
    if base in VARIANTS or not external.is_spec(base):
        return b""
    return _callable_bytes(external.load_factory(base))


def build_policy(spec: ControllerSpec, env: Any) -> Any:
    """A policy for ``env`` from a controller spec; BenchmarkError if it cannot be built."""
    if isinstance(spec, tuple):
        return spec[1](env)
    spec = split_label(spec)[1]
    if spec in VARIANTS:
        try:
            return controller(spec, env)
        except ValueError as err:  # a robot the baseline's design cannot take
            raise BenchmarkError(f"{spec}: {err}") from err
    if _is_external(spec):
        return external.build(spec, env)
    try:
        if spec in PRETRAINED:
            return LearnedPolicy.load(pretrained_path(env.spec.id, spec), env)
        if spec.endswith(".zip") or Path(spec).is_dir() or os.sep in spec:
            return LearnedPolicy.load(spec, env)
    except PolicyLoadError as err:
        raise BenchmarkError(str(err)) from err
    except ImportError as err:
        raise BenchmarkError(
            f"loading {spec} needs the training extra: {install_hint('train')} ({err})"
        ) from err
    raise BenchmarkError(
        f"unknown controller {spec!r}; use one of {sorted(VARIANTS)}, one of "
        f"{sorted(PRETRAINED)}, the path of a model.zip saved by `wipcart train`, or your "
        "own as module:make or file.py:make (`wipcart controllers` lists them all)"
    )


def _is_external(spec: str) -> bool:
    return spec not in VARIANTS and spec not in PRETRAINED and external.is_spec(spec)


def validate(
    env_ids: Sequence[str],
    controllers: Sequence[ControllerSpec],
    *,
    episodes: int,
    workers: int,
    split: str,
    env_kwargs: Mapping[str, Any] | None = None,
) -> None:
    """Refuse bad benchmark input before any file is written (BenchmarkError)."""
    check_settings(
        env_ids, controllers, episodes=episodes, workers=workers, split=split, env_kwargs=env_kwargs
    )
    for env_id in env_ids:
        env = make_checked_env(env_id, split=split, env_kwargs=env_kwargs)
        for spec in controllers:
            build_policy(spec, env)  # fails here, before any file is written
        env.close()


def check_settings(
    env_ids: Sequence[str],
    controllers: Sequence[ControllerSpec],
    *,
    episodes: int,
    workers: int,
    split: str,
    env_kwargs: Mapping[str, Any] | None = None,
) -> None:
    """The checks of :func:`validate` that need no env built (BenchmarkError)."""
    if episodes < 1:
        raise BenchmarkError(f"--episodes must be >= 1, got {episodes}")
    if workers < 1:
        raise BenchmarkError(f"--workers must be >= 1, got {workers}")
    check_split(split, BenchmarkError)
    for key, fix in (
        ("split", "use --split"),
        ("render_mode", "`wipcart evaluate --video` renders"),
    ):
        if key in (env_kwargs or {}):
            raise BenchmarkError(f"--env-arg may not set {key!r}: {fix}")
    if not controllers:
        raise BenchmarkError("no controllers given; pass --controllers a,b,...")
    names = [controller_name(c) for c in controllers]
    if len(set(names)) != len(names):
        raise BenchmarkError(f"controller names must be unique, got {names}")
    if len(set(env_ids)) != len(env_ids):
        raise BenchmarkError(f"env ids must be unique (each would run twice), got {env_ids}")
    for env_id in env_ids:
        check_env_id(env_id, BenchmarkError)


def make_checked_env(
    env_id: str, *, split: str, env_kwargs: Mapping[str, Any] | None = None
) -> gym.Env:
    """``gym.make(env_id, split=split, **env_kwargs)``, reset once (some arguments are only
    checked by a reset); a bad ``--env-arg`` is a BenchmarkError."""
    try:
        env = gym.make(env_id, split=split, **(env_kwargs or {}))
        env.reset(seed=0, options={"split": split})
    except (TypeError, ValueError) as err:
        raise BenchmarkError(f"--env-arg: {env_error_text(err)}") from err
    return env
