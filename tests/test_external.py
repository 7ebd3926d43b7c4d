"""Controllers of your own (wipcart.experiments.benchmark.external, docs/controllers.md): found by
``module:make``, ``file.py:make`` or an entry point, benchmarked as a shipped row, and a
malformed one refused with what it lacks."""

from __future__ import annotations

import csv
import importlib.metadata
import textwrap
from pathlib import Path

import pytest

from wipcart.agents.policies import PRETRAINED, PRETRAINED_ABOUT
from wipcart.baselines import VARIANTS
from wipcart.cli import main
from wipcart.experiments.benchmark import external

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
