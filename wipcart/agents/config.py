"""Training configuration: the shipped YAML files, ``--set`` overrides and their validation.

``wipcart/agents/configs/<algo>.yaml`` has a ``default`` section and optional
sections per env id; ``--set dotted.key=VALUE`` (a YAML value) overrides any
entry. Unknown keys and impossible values are refused before any training step.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

import yaml

from wipcart.agents.algorithms import ALGOS, TrainConfigError
from wipcart.agents.residual import RESIDUAL_INPUTS, check_residual_inputs
from wipcart.agents.wrapper import check_detector_penalty
from wipcart.core.checks import (
    check_choice,
    fade_fraction,
    one_line,
    parse_assignments,
    preview_horizons,
    yaml_value,
)

CONFIG_KEYS = frozenset(
    {
        "n_envs",
        "n_timesteps",
        "residual_scale",
        "include_signals",
        "normalize",
        "checkpoint_freq",
        "eval_freq",
        "eval_episodes",
        "policy",
        "policy_kwargs",
        "hyperparams",
        "action_noise_std",
        "action_repeat",
        "env_kwargs",
        "hold_zero",
        "residual_penalty",
        "cost_penalty",
        "zero_init_actor",
        "critic_warmup_steps",
        "warmup_noise_std",
        "keep_best",
        "preview_s",
        "common_episodes",
        "residual_inputs",
        "fade_above",
        "detector_penalty",
        "grip_penalty",
    }
)


def load_config(
    algo: str,
    env_id: str,
    path: str | None = None,
    overrides: Sequence[str] | None = None,
    text: str | None = None,
) -> dict[str, Any]:
    """The merged config for ``env_id``: file's ``default``, then its ``env_id`` section, then
    ``overrides`` (``dotted.key=YAML value``). ``text``, if given, is the content of ``path``
    already read (a sweep's driver sends it to its workers); messages still name ``path``."""
    check_choice(algo, ALGOS, "algo", TrainConfigError)
    source = f"shipped configs/{algo}.yaml" if path is None else path
    data = _read_config(algo, path, text, source)
    sections = [data.get("default"), data.get(env_id, {})] if isinstance(data, dict) else []
    if not sections or not all(isinstance(x, dict) for x in sections):
        raise TrainConfigError(
            f"{source} must be a mapping with a 'default' section, and it and a section per "
            "env id must be mappings of config keys"
        )
    cfg = _merge(data["default"], data.get(env_id, {}))
    _apply_overrides(cfg, overrides)
    _check_keys(cfg, algo, source)
    _check_values(cfg)
    return cfg


def _read_config(algo: str, path: str | None, text: str | None, source: str) -> Any:
    """The YAML of ``text``, else of ``path``, else of the shipped config of ``algo``."""
    try:
        if text is None and path is None:
            text = resources.files("wipcart.agents").joinpath(f"configs/{algo}.yaml").read_text()
        elif text is None:
            text = Path(path).read_text()
        return yaml.safe_load(text) or {}
    except (OSError, ValueError, yaml.YAMLError) as err:  # ValueError: not even text
        raise TrainConfigError(f"cannot read config {source}: {one_line(err)}") from err


def _apply_overrides(cfg: dict[str, Any], overrides: Sequence[str] | None) -> None:
    """``--set dotted.key=VALUE`` into ``cfg``, creating sections on the way."""
    for key, raw in parse_assignments(overrides, "--set").items():
        node = cfg
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise TrainConfigError(f"--set {key}: {part!r} is not a section of the config")
        node[parts[-1]] = yaml_value(raw, f"--set {key}", TrainConfigError)


def _check_keys(cfg: dict[str, Any], algo: str, source: str) -> None:
    """Unknown keys, missing counts and sections that are not mappings."""
    unknown = sorted(set(cfg) - CONFIG_KEYS)
    if unknown:
        raise TrainConfigError(
            f"unknown config key(s) {unknown} in {source}; valid ones are {sorted(CONFIG_KEYS)} "
            f"(the algorithm's own arguments go under hyperparams, e.g. --set "
            f"hyperparams.{unknown[0]}=...)"
        )
    required = ("n_envs", "n_timesteps", "checkpoint_freq", "eval_freq", "eval_episodes")
    missing = [key for key in required if key not in cfg]
    if missing:
        raise TrainConfigError(
            f"{source} lacks {missing}: a config file replaces the shipped one, so it needs "
            f"them too; start from a copy of wipcart/agents/configs/{algo}.yaml, or change a "
            "shipped value with --set (a sweep method's `set`)"
        )
    for key in required:
        if not isinstance(cfg.get(key), int) or cfg[key] < 1:
            raise TrainConfigError(
                f"config {key} must be a whole number >= 1, got {cfg.get(key)!r}"
            )
    for key in ("hyperparams", "policy_kwargs", "env_kwargs"):
        if cfg.get(key) is not None and not isinstance(cfg[key], dict):
            raise TrainConfigError(f"config {key} must be a mapping, got {cfg[key]!r}")


def check_combination(algo: str, base: str | None, cfg: dict[str, Any]) -> None:
    """Refuse options that the run's algo, base or ``n_envs`` cannot honour (call once
    ``n_envs`` is final: ``--n-envs`` overrides the file)."""
    if cfg.get("common_episodes") and (algo != "ars" or cfg["n_envs"] != 1):
        raise TrainConfigError(
            f"config common_episodes is for ARS with n_envs 1 (got algo {algo!r}, n_envs "
            f"{cfg['n_envs']}): it seeds the episodes of each update's candidates alike"
        )
    try:
        # The wrapper's and the composer's own checks, before any env is built.
        check_detector_penalty(cfg.get("detector_penalty", 0.0), base)
        check_residual_inputs(cfg.get("residual_inputs", "all"), base)
    except ValueError as err:
        raise TrainConfigError(f"config {err}") from None


class _Bound(NamedTuple):
    """A config value's type and range: above ``least`` (or at it, if ``inclusive``), and at
    most ``most``."""

    kind: type
    least: float
    inclusive: bool
    most: float = math.inf


_BOUNDS = {
    "residual_scale": _Bound(float, 0.0, False),
    "residual_penalty": _Bound(float, 0.0, True),
    "cost_penalty": _Bound(float, 0.0, True),
    "detector_penalty": _Bound(float, 0.0, True),
    "grip_penalty": _Bound(float, 0.0, True),
    "action_noise_std": _Bound(float, 0.0, True),
    "warmup_noise_std": _Bound(float, 0.0, True),
    "critic_warmup_steps": _Bound(int, 0, True),
    "action_repeat": _Bound(int, 1, True),
}
# Hyperparameters that SB3 and sb3-contrib take unchecked (a bad one fails deep inside
# with a traceback, or, as ARS with n_delta 0, never ends).
_HYPER_BOUNDS = {
    "learning_rate": _Bound(float, 0.0, False),
    "delta_std": _Bound(float, 0.0, False),
    "gamma": _Bound(float, 0.0, False, 1.0),
    "n_delta": _Bound(int, 1, True),
    "n_top": _Bound(int, 1, True),
    "n_eval_episodes": _Bound(int, 1, True),
    "n_steps": _Bound(int, 1, True),
    "batch_size": _Bound(int, 1, True),
    "n_epochs": _Bound(int, 1, True),
    "learning_starts": _Bound(int, 0, True),
    "buffer_size": _Bound(int, 1, True),
    "train_freq": _Bound(int, 1, True),  # or [n, "step" | "episode"], which SB3 checks itself
    "gae_lambda": _Bound(float, 0.0, True, 1.0),
    "clip_range": _Bound(float, 0.0, False),
    "target_kl": _Bound(float, 0.0, False),
}
_POLICY_BOUNDS = {"log_std_init": _Bound(float, -math.inf, False)}
_FLAGS = (
    "include_signals",
    "normalize",
    "hold_zero",
    "zero_init_actor",
    "keep_best",
    "common_episodes",
)


def _number_or_self(value: Any) -> Any:
    """``float(value)`` for a string that reads as a number, else ``value`` itself."""
    try:
        return float(value) if isinstance(value, str) else value
    except ValueError:
        return value


def _check_values(cfg: dict[str, Any]) -> None:
    """Refuse values of the wrong type or out of range before any env is built."""
    hp = cfg.get("hyperparams") or {}
    pk = cfg.get("policy_kwargs") or {}
    flags = [(cfg, key, key) for key in _FLAGS] + [(pk, "with_bias", "policy_kwargs.with_bias")]
    for node, key, name in flags:
        if key in node and not isinstance(node[key], bool):
            raise TrainConfigError(f"config {name} must be true or false, got {node[key]!r}")
    checks = [(cfg, key, key, bound) for key, bound in _BOUNDS.items()]
    checks += [(hp, key, f"hyperparams.{key}", bound) for key, bound in _HYPER_BOUNDS.items()]
    checks += [(pk, key, f"policy_kwargs.{key}", bound) for key, bound in _POLICY_BOUNDS.items()]
    for node, key, name, bound in checks:
        _check_bound(node, key, name, bound)
    _check_options(cfg, hp)


def _check_bound(node: dict[str, Any], key: str, name: str, bound: tuple) -> None:
    """``node[key]`` (called ``name``) within ``bound`` = (kind, least, inclusive, most);
    numbers YAML read as strings or counts written as floats are normalised in place."""
    kind, least, inclusive, most = bound
    value = node.get(key)
    if isinstance(value, str):  # YAML 1.1 reads 1e-4 (no dot) as a string
        value = node[key] = _number_or_self(value)
    if value is None or (key == "train_freq" and isinstance(value, list)):
        return
    if kind is int and isinstance(value, float) and value.is_integer():
        value = node[key] = int(value)  # 1e3 or 1000.0 for a count: SB3 takes it
    number = isinstance(value, int if kind is int else (int, float)) and not isinstance(value, bool)
    if not (number and math.isfinite(value)) or not (
        value >= least if inclusive else value > least
    ):
        what = "a whole number" if kind is int else "a number"
        limit = f">= {least}" if inclusive else f"> {least}"
        raise TrainConfigError(f"config {name} must be {what} {limit}, got {value!r}")
    if value > most:
        raise TrainConfigError(f"config {name} must be <= {most:g}, got {value!r}")


def _check_options(cfg: dict[str, Any], hp: dict[str, Any]) -> None:
    """The residual's options (preview, inputs, fade) and ARS's n_top against n_delta."""
    preview = cfg.get("preview_s")
    if isinstance(preview, list):  # as for the bounds, for each look-ahead
        preview = cfg["preview_s"] = [_number_or_self(t) for t in preview]
    if preview is not None:
        try:
            preview_horizons(preview)
        except ValueError as err:
            raise TrainConfigError(f"config {err}") from None
    if "residual_inputs" in cfg:
        check_choice(
            cfg["residual_inputs"], RESIDUAL_INPUTS, "config residual_inputs", TrainConfigError
        )
    try:
        fade_fraction(cfg.get("fade_above"))
    except ValueError as err:
        raise TrainConfigError(f"config {err}") from None
    if (hp.get("n_top") or 0) > (hp.get("n_delta") or math.inf):  # None: ARS's default
        raise TrainConfigError(
            f"config hyperparams.n_top ({hp['n_top']}) must be <= hyperparams.n_delta"
            f" ({hp['n_delta']}): ARS keeps the best n_top of its n_delta directions"
        )


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out
