"""Training configuration: the shipped YAML files, ``--set`` overrides and their validation.

``wipcart/agents/configs/<algo>.yaml`` has a ``default`` section and optional
sections per env id; ``--set dotted.key=VALUE`` (a YAML value) overrides any
entry. The merged config is validated by the pydantic model :class:`TrainConfig`
(:mod:`wipcart.core.validation`): unknown keys and impossible values are refused
before any training step, and a key left out takes ``train``'s default.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import yaml
from pydantic import (
    AfterValidator,
    ConfigDict,
    PlainSerializer,
    StrictBool,
    WrapValidator,
    model_validator,
)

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
from wipcart.core.validation import (
    Section,
    Wording,
    checked,
    choice,
    explained,
    number,
    number_from_text,
    validate,
)

Count = number(whole=True, ge=1)
Positive = number(gt=0)
NonNegative = number(ge=0)
Flag = explained(StrictBool, "true or false")
Kwargs = explained(dict[Any, Any], "a mapping")


def _lists_to_sb3(value: Any, handler: Any) -> Any:
    """``train_freq`` may be ``[n, "step" | "episode"]``, which SB3 checks itself."""
    return value if isinstance(value, list) else handler(value)


# A count, or a list passed on as written (and dumped so: not as the count it is not).
TrainFreq = Annotated[Count, WrapValidator(_lists_to_sb3), PlainSerializer(lambda value: value)]


def _preview(value: Any) -> Any:
    """``preview_s`` with each look-ahead written as text read as a number (as
    :func:`~wipcart.core.validation.number` reads one), refused by the residual's own check."""
    if isinstance(value, list):
        value = [number_from_text(t) for t in value]
    if value is not None:
        preview_horizons(value)
    return value


class Hyperparams(Section):
    """The algorithm's keyword arguments. Those SB3 and sb3-contrib take unchecked are checked
    here (a bad one fails deep inside with a traceback, or, as ARS with n_delta 0, never
    ends); the algorithm's constructor judges the others."""

    model_config = ConfigDict(extra="allow")

    learning_rate: Positive | None = None
    delta_std: Positive | None = None
    gamma: number(gt=0, le=1) | None = None
    n_delta: Count | None = None
    n_top: Count | None = None
    n_eval_episodes: Count | None = None
    n_steps: Count | None = None
    batch_size: Count | None = None
    n_epochs: Count | None = None
    learning_starts: number(whole=True, ge=0) | None = None
    buffer_size: Count | None = None
    train_freq: TrainFreq | None = None
    gae_lambda: number(ge=0, le=1) | None = None
    clip_range: Positive | None = None
    target_kl: Positive | None = None

    @model_validator(mode="after")
    def _n_top_of_n_delta(self) -> Hyperparams:
        if (self.n_top or 0) > (self.n_delta or math.inf):  # None: ARS's default
            raise ValueError(
                f"hyperparams.n_top ({self.n_top}) must be <= hyperparams.n_delta"
                f" ({self.n_delta}): ARS keeps the best n_top of its n_delta directions"
            )
        return self


class PolicyKwargs(Section):
    """The policy's keyword arguments; SB3 judges those not declared here."""

    model_config = ConfigDict(extra="allow")

    log_std_init: number() | None = None
    with_bias: Flag = None


class TrainConfig(Section):
    """A training config: the five counts are required (a file replaces the shipped one);
    any other key left out takes ``train``'s default (a flag given must be a bool).
    ``num_envs`` trains on that many worlds of the batched env (``num_threads`` threads)
    instead of ``n_envs`` copies in ``DummyVecEnv``; it then replaces ``n_envs``."""

    n_envs: Count
    num_envs: Count | None = None
    num_threads: Count | None = None
    n_timesteps: Count
    checkpoint_freq: Count
    eval_freq: Count
    eval_episodes: Count
    policy: Any = None
    policy_kwargs: PolicyKwargs | None = None
    hyperparams: Hyperparams | None = None
    env_kwargs: Kwargs | None = None
    residual_scale: Positive | None = None
    residual_penalty: NonNegative | None = None
    cost_penalty: NonNegative | None = None
    detector_penalty: NonNegative | None = None
    grip_penalty: NonNegative | None = None
    action_noise_std: NonNegative | None = None
    warmup_noise_std: NonNegative | None = None
    critic_warmup_steps: number(whole=True, ge=0) | None = None
    action_repeat: Count | None = None
    include_signals: Flag = None
    normalize: Flag = None
    hold_zero: Flag = None
    zero_init_actor: Flag = None
    keep_best: Flag = None
    common_episodes: Flag = None
    preview_s: Annotated[Any, AfterValidator(_preview)] = None
    residual_inputs: choice(RESIDUAL_INPUTS) = None
    fade_above: Annotated[Any, checked(fade_fraction)] = None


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
    wording = Wording(
        source=source,
        noun="config",
        prefix="config ",
        unknown_hint=" (the algorithm's own arguments go under hyperparams, e.g. --set "
        "hyperparams.{key}=...)",
        missing_hint=": a config file replaces the shipped one, so it needs them too; start "
        f"from a copy of wipcart/agents/configs/{algo}.yaml, or change a shipped value with "
        "--set (a sweep method's `set`)",
    )
    checked_cfg = validate(TrainConfig, cfg, TrainConfigError, wording)
    return _as_written(checked_cfg.model_dump(exclude_unset=True), cfg)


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


def check_combination(algo: str, base: str | None, cfg: dict[str, Any]) -> None:
    """Refuse options that the run's algo, base or ``n_envs`` cannot honour (call once
    ``n_envs`` is final: ``--n-envs`` overrides the file)."""
    if cfg.get("common_episodes") and cfg.get("num_envs") is not None:
        raise TrainConfigError(
            "config common_episodes seeds the episodes of ARS's candidates, which it "
            "evaluates one after another on one env; with --num-envs they run side by side "
            "in the batched env's worlds: drop --num-envs (or --set num_envs=null) to keep "
            "common_episodes, or set common_episodes false (--set common_episodes=false)"
        )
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


def apply_env_counts(
    cfg: dict[str, Any],
    *,
    n_envs: int | None = None,
    num_envs: int | None = None,
    num_threads: int | None = None,
) -> None:
    """Put the command line's env counts into ``cfg`` and check them: ``n_envs`` copies in
    ``DummyVecEnv``, or ``num_envs`` worlds of the batched env on ``num_threads`` threads,
    whose count then replaces ``n_envs`` (the envs SB3 sees)."""
    if n_envs is not None and num_envs is not None and n_envs != num_envs:
        raise TrainConfigError(
            f"--n-envs {n_envs} (DummyVecEnv copies) and --num-envs {num_envs} (batched "
            "worlds) disagree: give --num-envs alone for the batched env, --n-envs alone for "
            "DummyVecEnv"
        )
    for key, value in (("n_envs", n_envs), ("num_envs", num_envs), ("num_threads", num_threads)):
        if value is None:
            continue
        if value < 1:
            flag = "--" + key.replace("_", "-")
            raise TrainConfigError(f"{flag} must be >= 1, got {value}")
        cfg[key] = value
    if cfg.get("num_envs") is None:
        if cfg.get("num_threads") is not None:
            raise TrainConfigError(
                "--num-threads sets the threads of the batched env, which --num-envs N "
                "selects: add --num-envs (DummyVecEnv copies step on one thread)"
            )
        return
    if n_envs is not None and n_envs != cfg["num_envs"]:
        raise TrainConfigError(
            f"--n-envs {n_envs} (DummyVecEnv copies) and the config's num_envs "
            f"{cfg['num_envs']} (batched worlds) disagree: give --num-envs instead"
        )
    cfg["n_envs"] = cfg["num_envs"]


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _as_written(value: Any, written: Any) -> Any:
    """``value``, a model's dump of ``written``, with the keys in their written order (a
    model puts its declared keys first): the config as the user wrote it, numbers read."""
    if isinstance(value, dict) and isinstance(written, dict):
        return {key: _as_written(value[key], written[key]) for key in written}
    return value
