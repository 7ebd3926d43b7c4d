"""Controllers from outside wipcart: an importable object, a Python file, or an entry point.

A benchmark's ``--controllers`` and training's ``--base`` accept, beside wipcart's own names:

- ``package.module:make``: the object ``make`` of an importable module;
- ``path/to/file.py:make``: the object ``make`` of a Python file (it need not be installed);
- ``NAME``: a controller an installed package registers under the entry-point group
  :data:`ENTRY_POINT_GROUP` (``[project.entry-points."wipcart.controllers"]`` in its
  pyproject.toml, ``NAME = "package.module:make"``).

The object is a factory: ``make(env)`` returns the controller for that env (a class whose
constructor takes the env is one). The controller keeps one small protocol, checked when
it is built:

- ``controller(obs)``: the observation (a float array, the env's observation space; its
  columns are named in :mod:`wipcart.core.observation`) in, the action out: the motor
  torque as a fraction of the torque limit, a float array of shape (1,) in [-1, 1];
- ``controller.reset()``: called before each episode; the episode's seed, robot and
  sensing reach the controller only through what it observes (and ``env`` at build time:
  ``env.unwrapped.nominal_params`` holds the nominal robot, ``env.unwrapped.dt`` the
  control period in s).

What a residual needs of its base beyond this (optional ``applied(action)`` and
``signals``) is :class:`wipcart.agents.residual.ExternalBase`'s.
"""

from __future__ import annotations

import functools
import importlib
import importlib.metadata
import importlib.util
import sys
from pathlib import Path
from typing import Any

from wipcart.core.errors import UsageError

ENTRY_POINT_GROUP = "wipcart.controllers"
PROTOCOL = (
    "a factory make(env) -> controller, where controller(obs) returns the action (the "
    "torque / the limit, shape (1,), in [-1, 1]) and controller.reset() starts an episode"
)


class ExternalControllerError(UsageError):
    """An external controller that cannot be found or does not keep the protocol."""


def is_import_spec(spec: str) -> bool:
    """``module:attr`` or ``file.py:attr`` (not a path that merely holds a colon)."""
    where, sep, attr = spec.rpartition(":")
    return bool(sep and where and attr.isidentifier())


def is_spec(spec: str) -> bool:
    """``spec`` names a controller of your own: an import spec or a registered name."""
    return is_import_spec(spec) or spec in registered()


@functools.cache  # scanning the installed distributions takes ms; they do not change
def registered() -> dict[str, importlib.metadata.EntryPoint]:
    """Controllers installed packages register under :data:`ENTRY_POINT_GROUP`, by name."""
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def label(spec: str) -> str:
    """A spec's name in result files: ``file.make`` for ``path/file.py:make``,
    ``module.make`` for ``package.module:make``; an entry point's own name."""
    if not is_import_spec(spec):
        return spec
    where, _, attr = spec.rpartition(":")
    stem = Path(where).stem if where.endswith(".py") else where.rsplit(".", 1)[-1]
    return f"{stem}.{attr}"


def absolute(spec: str) -> str:
    """``spec`` as a saved policy records it: a file's path made absolute (the policy then
    finds its base from any working directory), any other spec as it is."""
    where, _, attr = spec.rpartition(":")
    if is_import_spec(spec) and where.endswith(".py"):
        return f"{Path(where).resolve()}:{attr}"
    return spec


def load_factory(spec: str) -> Any:
    """The factory a spec names; ExternalControllerError if it cannot be found or called."""
    if spec in registered() and not is_import_spec(spec):
        try:
            factory = registered()[spec].load()
        except Exception as err:  # a broken plug-in: name it, no traceback
            raise ExternalControllerError(
                f"entry point {spec!r} of {ENTRY_POINT_GROUP} cannot be loaded: {err}"
            ) from err
    else:
        where, _, attr = spec.rpartition(":")
        module = _module(where, spec)
        if not hasattr(module, attr):
            raise ExternalControllerError(f"{spec}: {where} has no {attr!r}")
        factory = getattr(module, attr)
    if not callable(factory):
        raise ExternalControllerError(
            f"{spec} is not callable (a {type(factory).__name__!r}); it must be {PROTOCOL}"
        )
    return factory


def build(spec: str, env: Any) -> Any:
    """The controller of ``spec`` for ``env``, checked against the protocol."""
    factory = load_factory(spec)
    try:
        controller = factory(env)
    except Exception as err:  # the user's code: say whose, keep the cause
        raise ExternalControllerError(f"{spec}(env) raised {type(err).__name__}: {err}") from err
    missing = [
        name
        for name, ok in (
            ("__call__(obs)", callable(controller)),
            ("reset()", callable(getattr(controller, "reset", None))),
        )
        if not ok
    ]
    if missing:
        raise ExternalControllerError(
            f"{spec}(env) returned a {type(controller).__name__!r} without "
            f"{' and '.join(missing)}; it must be {PROTOCOL}"
        )
    return controller


def _module(where: str, spec: str) -> Any:
    if where.endswith(".py"):
        path = Path(where)
        if not path.is_file():
            raise ExternalControllerError(f"{spec}: no file {path}")
        return _file_module(path.resolve(), spec)
    try:
        return importlib.import_module(where)
    except ImportError as err:
        raise ExternalControllerError(f"{spec}: cannot import {where} ({err})") from err


@functools.cache  # run once per process: fingerprint, checks and every env build share it
def _file_module(path: Path, spec: str) -> Any:
    name = f"wipcart_external_{path.stem}"
    loader = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(loader)
    sys.modules[name] = module  # worker processes and pickles find it by name
    try:
        loader.loader.exec_module(module)
    except Exception as err:
        del sys.modules[name]
        raise ExternalControllerError(
            f"{spec}: running {path} raised {type(err).__name__}: {err}"
        ) from err
    return module
