"""Controllers of your own (wipcart.agents.external, docs/controllers.md): found by
``module:make``, ``file.py:make`` or an entry point, benchmarked as a shipped row, and a
malformed one refused with what it lacks."""

from __future__ import annotations

import csv
import importlib.metadata
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from wipcart.agents import external
from wipcart.agents.policies import PRETRAINED, PRETRAINED_ABOUT
from wipcart.baselines import VARIANTS
from wipcart.cli import main

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "my_controller.py"
ENV = "wipcart/PushCartRamp-v2"


def _write(folder: Path, name: str, body: str) -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(body))
    return path


def _episodes(out: Path) -> dict[str, list[float]]:
    rows = {}
    with open(out / "episodes.csv", newline="") as fh:
        for r in sorted(csv.DictReader(fh), key=lambda r: int(r["episode"])):
            rows.setdefault(r["controller"], []).append(float(r["rms_tracking_error_m"]))
    return rows


def test_the_example_without_integral_action_is_the_lqr_row_to_the_last_digit(tmp_path):
    # examples/my_controller.py is LQR with the paper's weights plus integral action: with
    # none it computes what `lqr` computes, so the paired episodes agree exactly, also when
    # two worker processes load the file.
    zero = _write(
        tmp_path,
        "zero.py",
        f"""
        import importlib.util
        spec = importlib.util.spec_from_file_location("lqi_example", {str(EXAMPLE)!r})
        lqi = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(lqi)

        def make(env):
            p, dt = dict(env.unwrapped.nominal_params), env.unwrapped.dt
            return lqi.Lqi(p, dt, integral_rate_per_s=0.0)
        """,
    )
    out = tmp_path / "b"
    args = ["benchmark", "--env", ENV, "--controllers", f"lqr,{zero}:make,{EXAMPLE}:make"]
    assert main([*args, "--episodes", "2", "--workers", "2", "--out", str(out)]) == 0
    rows = _episodes(out)
    assert rows["zero.make"] == rows["lqr"]
    assert rows["my_controller.make"] != rows["lqr"]  # the integral acts
    assert "| `my_controller.make` |" in (out / "summary.md").read_text()


def test_a_controller_of_an_importable_module_and_of_an_entry_point(tmp_path, monkeypatch):
    _write(
        tmp_path,
        "my_ctrls.py",
        """
        import numpy as np

        class Still:
            def __init__(self, env):
                self.calls = 0
            def reset(self):
                self.calls = 0
            def __call__(self, obs):
                return np.zeros(1, dtype=np.float32)
        """,
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    group = external.ENTRY_POINT_GROUP
    ep = importlib.metadata.EntryPoint(name="still", value="my_ctrls:Still", group=group)
    monkeypatch.setattr(external, "registered", lambda: {"still": ep})
    out = tmp_path / "b"
    args = ["benchmark", "--env", ENV, "--controllers", "my_ctrls:Still,still", "--episodes"]
    assert main([*args, "1", "--workers", "1", "--out", str(out)]) == 0
    rows = _episodes(out)
    assert rows["my_ctrls.Still"] == rows["still"]  # one class, found both ways


BAD = [
    ("missing.py:make", "no file"),
    ("ctrl.py:nope", "has no 'nope'"),
    ("ctrl.py:number", "is not callable (a 'int'); it must be a factory make(env) ->"),
    ("ctrl.py:no_reset", "returned a 'NoReset' without reset(); it must be a factory"),
    ("ctrl.py:not_callable", "returned a 'object' without __call__(obs) and reset()"),
    ("ctrl.py:raises", "ctrl.py:raises(env) raised ZeroDivisionError"),
    ("no_such_module_xyz:make", "cannot import no_such_module_xyz"),
]


@pytest.mark.parametrize(("spec", "message"), BAD, ids=[m for _, m in BAD])
def test_a_malformed_controller_is_refused_with_what_it_lacks(
    tmp_path, monkeypatch, capsys, spec, message
):
    _write(
        tmp_path,
        "ctrl.py",
        """
        number = 3

        class NoReset:
            def __init__(self, env):
                pass
            def __call__(self, obs):
                return obs[:1]

        def no_reset(env):
            return NoReset(env)

        def not_callable(env):
            return object()

        def raises(env):
            return 1 / 0
        """,
    )
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "never"
    args = ["benchmark", "--env", ENV, "--controllers", f"lqr,{spec}", "--episodes", "1"]
    assert main([*args, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_the_controllers_command_names_every_controller_with_a_line(capsys, monkeypatch):
    ep = importlib.metadata.EntryPoint(name="still", value="my_ctrls:Still", group="g")
    monkeypatch.setattr(external, "registered", lambda: {"still": ep})
    assert main(["controllers"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = {line.split()[0] for line in lines}
    assert {*VARIANTS, *PRETRAINED, "still", "package.module:make"} <= names
    assert all(len(line.split(maxsplit=1)) == 2 for line in lines)  # each with what it is
    assert set(PRETRAINED_ABOUT) == set(PRETRAINED)


BASES = """
import numpy as np

import my_controller  # examples/my_controller.py, on sys.path


class Told(my_controller.Lqi):
    '''The example's LQI, told of the action the residual made (and, if signalled, showing
    the learner its integral as a disturbance estimate and a safe hold of its own).'''

    def __init__(self, env, signalled=False):
        super().__init__(dict(env.unwrapped.nominal_params), env.unwrapped.dt)
        self.told = []
        if signalled:
            self.signals = {"tau_d_hat_nm": [0.0], "theta_ff_rad": 0.0, "safe_hold": False}

    def applied(self, action):
        self.told.append(action)

    def __call__(self, obs):
        action = super().__call__(obs)
        if hasattr(self, "signals"):
            self.signals["tau_d_hat_nm"] = [self.k_i * self.integral_rad_s]
        return action


def told(env):
    return Told(env)


def signalled(env):
    return Told(env, signalled=True)


class Constant:
    def __init__(self, action):
        self.action = action

    def reset(self):
        pass

    def __call__(self, obs):
        return np.array(self.action)


def newton_metres(env):  # 3 N m, not a fraction of the torque limit
    return Constant([3.0])


def two_numbers(env):
    return Constant([0.1, 0.2])
"""


@pytest.fixture
def bases(tmp_path, monkeypatch):
    """ctrl.py with bases of your own built on examples/my_controller.py, as a spec prefix."""
    monkeypatch.syspath_prepend(str(EXAMPLE.parent))
    return f"{_write(tmp_path, 'bases.py', BASES)}:"


def test_a_base_of_your_own_under_a_zero_residual_is_the_base_and_is_told_what_is_applied(bases):
    from wipcart.agents.wrapper import ResidualWrapper

    alone = gym.make(ENV)
    lqi = external.build(f"{bases}told", alone)
    obs, _ = alone.reset(seed=4)
    lqi.reset()
    expected = []
    for _ in range(300):
        obs, *_ = alone.step(lqi(obs))
        expected.append(obs)
    wrapped = ResidualWrapper(gym.make(ENV), f"{bases}told", scale=0.2, include_signals=False)
    view, _ = wrapped.reset(seed=4)
    assert view.shape == obs.shape  # no signals: the learner sees the env's observation
    seen = [wrapped.step(np.zeros(1, dtype=np.float32))[0] for _ in range(300)]
    assert np.array_equal(np.array(seen), np.array(expected))  # to the last digit
    base = wrapped.composer.base.controller
    assert base.told == []  # the residual changed nothing: nothing to tell
    _, _, _, _, info = wrapped.step(np.array([0.5], dtype=np.float32))
    applied = info["base_action"] + info["residual_action"]
    assert base.told == [pytest.approx(applied)]
    assert info["residual_action"] == pytest.approx(0.1, abs=1e-6)


def test_a_base_with_signals_shows_them_and_its_hold_zeroes_the_residual(bases):
    from wipcart.agents.residual import SIGNAL_NAMES, make_composer

    env = gym.make(ENV)
    composer = make_composer(env, f"{bases}signalled", 0.5, True, hold_zero=True)
    obs, _ = env.reset(seed=0)
    composer.reset()
    view = composer.observe(obs)
    assert view.shape == (len(obs) + len(SIGNAL_NAMES),)
    base = composer.base.controller
    assert view[len(obs)] == pytest.approx(base.signals["tau_d_hat_nm"][0])
    assert composer.compose(np.ones(1))[0] != composer.base_action
    base.signals["safe_hold"] = True  # the base's own hold: the residual waits
    assert composer.compose(np.ones(1))[0] == composer.base_action


def test_a_bases_action_is_clipped_as_the_env_would_and_a_malformed_one_named(bases):
    from wipcart.agents.residual import make_composer

    env = gym.make(ENV)
    obs, _ = env.reset(seed=0)
    composer = make_composer(env, f"{bases}newton_metres", 0.5, False)
    composer.observe(obs)
    assert composer.base_action == 1.0  # the torque limit: what the env would apply
    assert composer.compose(np.array([-1.0]))[0] == pytest.approx(0.5)
    composer = make_composer(env, f"{bases}two_numbers", 0.5, False)
    with pytest.raises(ValueError, match=r"bases.py:two_numbers: action must have shape \(1,\)"):
        composer.observe(obs)


def test_a_base_without_signals_is_refused_before_training_with_what_it_lacks(
    bases, tmp_path, capsys
):
    out = tmp_path / "run"
    args = ["train", "--env", ENV, "--algo", "ars", "--base", f"{bases}told", "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"{bases}told(env) returned a 'Told' without signals ['tau_d_hat_nm'," in err
    assert "train with --set include_signals=false, or give the controller a mapping" in err
    assert not out.exists()
    more = ["--set", "include_signals=false", "--set", "detector_penalty=1"]
    assert main([*args, *more]) == 2
    assert f"and base '{bases}told' has none" in capsys.readouterr().err
    assert main([*args[:-4], "--base", "ctrl.py:make", "--out", str(out)]) == 2
    assert f"{Path('ctrl.py').resolve()}:make: no file" in capsys.readouterr().err


def test_a_base_spec_is_recorded_with_its_files_absolute_path(monkeypatch, tmp_path):
    from wipcart.agents.residual import check_base

    monkeypatch.chdir(tmp_path)
    assert check_base("ctrl.py:make") == f"{tmp_path.resolve() / 'ctrl.py'}:make"
    assert check_base("my_package.controllers:make") == "my_package.controllers:make"
    assert check_base("lqr") == "lqr" and check_base("none") is None
    with pytest.raises(ValueError, match=r"unknown --base 'pid'; .* or a controller of your own"):
        check_base("pid")
