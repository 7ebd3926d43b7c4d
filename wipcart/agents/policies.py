"""Learned policies as controllers: a saved SB3 model and the residual composition it used.

A training run writes, in one directory, ``model.zip`` (the SB3 model),
``vecnormalize.pkl`` (observation statistics, if normalised) and
``manifest.json`` (algorithm, baseline, residual scale, env id and kwargs,
versions, seeds). :meth:`LearnedPolicy.load` needs all three to rebuild the
controller for an env; it never updates the statistics.
"""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from wipcart.agents.algorithms import TrainConfigError, algo_class
from wipcart.agents.residual import LEGACY_SIGNALS, ResidualComposer, make_composer
from wipcart.core.checks import check_choice
from wipcart.core.errors import UsageError
from wipcart.core.files import read_json_object

PRETRAINED_DIR = Path(__file__).parent / "pretrained"
# Controller names of the shipped policies and their directory in pretrained/<Scenario>/.
PRETRAINED = {
    "residual_pretrained": "residual",  # ARS residual on lqr_dob_ff (the paper)
    "residual_tuned_pretrained": "residual_tuned",  # ARS residual on lqr_dob_ff_tuned
    "pure_rl_pretrained": "pure_rl",  # PPO, no baseline
    "residual_handforce_pretrained": "residual_handforce",  # v0's PPO residual
}
# What each shipped policy is, for `wipcart controllers`.
PRETRAINED_ABOUT = {
    "residual_pretrained": "shipped ARS residual on lqr_dob_ff, per scenario and env version",
    "residual_tuned_pretrained": "shipped ARS residual on lqr_dob_ff_tuned, per scenario and "
    "env version",
    "pure_rl_pretrained": "shipped PPO policy without a base controller, per scenario and "
    "env version",
    "residual_handforce_pretrained": "v0's PPO residual on lqr_dob_ff_handforce "
    "(PushCartRamp-v1 only)",
}


class PolicyLoadError(UsageError):
    """A model file or its manifest cannot be used; the message says what is missing."""


class LearnedPolicy:
    """An SB3 policy acting through a :class:`ResidualComposer` (deterministic actions).

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
        The trained model.
    composer : ResidualComposer
        The baseline and residual scale the model was trained with.
    obs_mean, obs_var : ndarray or None
        Observation normalisation statistics (VecNormalize); None for raw observations.
    clip_obs, epsilon : float
        VecNormalize's clipping and epsilon.
    name : str
        Label in reports.
    """

    def __init__(
        self,
        model: Any,
        composer: ResidualComposer,
        *,
        obs_mean: np.ndarray | None = None,
        obs_var: np.ndarray | None = None,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
        name: str = "learned",
        action_repeat: int = 1,
    ) -> None:
        self.model = model
        self.composer = composer
        self.obs_mean = obs_mean
        self.obs_std = None if obs_var is None else np.sqrt(obs_var + epsilon)
        self.clip_obs = clip_obs
        self.name = name
        self.action_repeat = action_repeat
        self.signals: dict[str, Any] = {}
        self._step = 0
        self._residual = np.zeros(1, dtype=np.float32)
        # A recurrent policy (RecurrentPPO) carries its LSTM state through the episode.
        self._recurrent = hasattr(getattr(model, "policy", None), "lstm_actor")
        self._lstm_state: Any = None

    def reset(self) -> None:
        """Start an episode: reset the baseline under the residual (and the LSTM's memory)."""
        self.composer.reset()
        self._step = 0
        self._lstm_state = None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        view = self.composer.observe(obs)
        # As in training (ResidualWrapper): the model decides every action_repeat steps.
        if self._step % self.action_repeat == 0:
            if self.obs_mean is not None:
                view = np.clip((view - self.obs_mean) / self.obs_std, -self.clip_obs, self.clip_obs)
            view = view.astype(np.float32)
            if self._recurrent:
                start = np.array([self._lstm_state is None])
                self._residual, self._lstm_state = self.model.predict(
                    view, state=self._lstm_state, episode_start=start, deterministic=True
                )
            else:
                self._residual, _ = self.model.predict(view, deterministic=True)
        self._step += 1
        env_action = self.composer.compose(self._residual)
        if self.composer.base is not None:
            self.signals = self.composer.base.signals
        return env_action

    @classmethod
    def load(cls, path: str | Path, env: Any) -> LearnedPolicy:
        """Load ``model.zip`` (or its run directory) with its manifest, for ``env``."""
        model_path, manifest = read_manifest(path)
        model = _sb3_model(model_path, manifest, env)
        composer, action_repeat = _composer(model_path, manifest, env)
        mean, var, clip, eps = _normalisation(model_path, manifest)
        expected = composer.observation_space(env.observation_space).shape
        if model.observation_space.shape != expected:
            raise PolicyLoadError(
                f"{model_path} expects observations of shape {model.observation_space.shape}, "
                f"but {manifest['env_id']} with base {manifest['base']!r}, signals "
                f"{manifest.get('signals', list(LEGACY_SIGNALS))} and preview_s "
                f"{manifest.get('preview_s') or []} (residual_inputs "
                f"{manifest.get('residual_inputs', 'all')!r}) gives {expected}"
            )
        return cls(
            model,
            composer,
            obs_mean=mean,
            obs_var=var,
            clip_obs=clip,
            epsilon=eps,
            name=manifest.get("name") or model_path.parent.name,
            action_repeat=action_repeat,
        )


def _sb3_model(model_path: Path, manifest: dict[str, Any], env: Any) -> Any:
    """The SB3 model of ``model_path``, warning if ``env`` is not the one it trained on."""
    import torch

    # One observation at a time gains nothing from intra-op threads, and OpenMP
    # threads in the harness's forked workers crawl (seen: 7 % CPU per worker).
    torch.set_num_threads(1)
    try:
        algo = algo_class(manifest["algo"])
    except TrainConfigError as err:
        raise PolicyLoadError(f"{model_path}: {err}") from err
    env_id = env.unwrapped.spec.id if env.unwrapped.spec else None
    if env_id != manifest["env_id"].rpartition(":")[2]:  # "module:id" makes the id's env
        warnings.warn(
            f"{model_path} was trained on {manifest['env_id']}; evaluating it on {env_id}",
            stacklevel=3,
        )
    try:
        return algo.load(model_path, device="cpu")
    except Exception as err:  # a truncated or foreign zip: say so, not a traceback
        raise PolicyLoadError(f"cannot read SB3 model {model_path}: {err}") from err


def _composer(model_path: Path, manifest: dict[str, Any], env: Any) -> tuple[ResidualComposer, int]:
    """The residual composition the manifest records, for ``env``, and its action repeat."""
    try:
        composer = make_composer(
            env,
            manifest["base"],
            manifest["residual_scale"],
            manifest["include_signals"],
            hold_zero=manifest.get("hold_zero", False),
            signals=tuple(manifest.get("signals", LEGACY_SIGNALS)),
            preview_s=manifest.get("preview_s"),
            inputs=manifest.get("residual_inputs", "all"),
            fade_above=manifest.get("fade_above"),
        )
        return composer, int(manifest.get("action_repeat", 1))
    except (ValueError, TypeError) as err:  # a hand-edited manifest: which file, no traceback
        raise PolicyLoadError(f"{model_path.parent / 'manifest.json'}: {err}") from err


def _normalisation(
    model_path: Path, manifest: dict[str, Any]
) -> tuple[np.ndarray | None, np.ndarray | None, float, float]:
    """VecNormalize's (mean, var, clip_obs, epsilon) saved beside the model, if normalised."""
    if not manifest.get("normalize"):
        return None, None, 10.0, 1e-8
    stats = model_path.parent / "vecnormalize.pkl"
    if not stats.exists():
        raise PolicyLoadError(f"{model_path}: manifest says normalised but {stats} is missing")
    try:
        with open(stats, "rb") as fh:
            vn = pickle.load(fh)
        return vn.obs_rms.mean, vn.obs_rms.var, vn.clip_obs, vn.epsilon
    except Exception as err:  # truncated or foreign, as for the model
        raise PolicyLoadError(f"cannot read normalisation {stats}: {err}") from err


def read_manifest(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """``(model_path, manifest)`` of a model file or run directory; PolicyLoadError if unusable."""
    p = Path(path)
    model_path = p / "model.zip" if p.is_dir() else p
    if not model_path.is_file():
        raise PolicyLoadError(f"no model file at {model_path}")
    manifest_path = model_path.parent / "manifest.json"
    if not manifest_path.is_file():
        raise PolicyLoadError(
            f"{model_path} has no manifest.json beside it; wipcart needs it to know the algo, "
            "baseline and residual scale (train with `wipcart train` to get one)"
        )
    try:
        manifest = read_json_object(manifest_path)
    except ValueError as err:
        raise PolicyLoadError(f"{manifest_path} is not valid JSON: {err}") from err
    missing = {"algo", "base", "residual_scale", "include_signals", "env_id"} - set(manifest)
    if missing:
        raise PolicyLoadError(
            f"{manifest_path} lacks {sorted(missing)}; retrain with `wipcart train` to get a "
            "complete manifest"
        )
    return model_path, manifest


def scenario_dir(env_id: str, root: Path = PRETRAINED_DIR) -> Path:
    """Where the policies shipped for ``env_id`` live: ``root/<Scenario>`` for ``-v0`` and
    ``-v1``, ``root/<Scenario>-vN`` from ``-v2`` (a policy trained on one version's sensing
    and physics is another version's only by accident)."""
    scenario, version = env_id.split("/")[-1].rsplit("-v", 1)
    return root / (scenario if int(version) <= 1 else f"{scenario}-v{version}")


def pretrained_path(env_id: str, name: str) -> Path:
    """The shipped policy ``name`` for ``env_id``'s scenario; PolicyLoadError if none is."""
    check_choice(name, sorted(PRETRAINED), "pretrained policy", PolicyLoadError)
    d = scenario_dir(env_id) / PRETRAINED[name]
    if not (d / "model.zip").is_file():
        shipped = sorted(
            f"{p.parent.parent.name}/{p.parent.name}" for p in PRETRAINED_DIR.glob("*/*/model.zip")
        )
        raise PolicyLoadError(
            f"no {name} policy is shipped for {env_id}; shipped: {shipped or 'none'}"
        )
    return d / "model.zip"
