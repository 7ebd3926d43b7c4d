"""The progress bars of the long commands: each counts the command's work against its
total, a resumed run starts at the work done before, and ``--no-progress`` makes none.

The training bar is tested in test_training.py, the reproduction's in test_reproduce.py,
the tuner's in test_calibration.py and the sweep's in test_sweep.py (each on the run
those files make anyway)."""

from __future__ import annotations

import sys

from wipcart.cli import main
from wipcart.core.progress import progress_bar
from wipcart.experiments.benchmark.results import read_csv

# A controller that never pushes: the pendulum falls within a second, so an episode is
# cheap and the bars count many of them.
FALLS = """import numpy as np


class Falls:
    def reset(self):
        pass

    def __call__(self, obs):
        return np.zeros(1, np.float32)


def make(env):
    return Falls()
"""


def _falling(tmp_path) -> str:
    path = tmp_path / "falls.py"
    path.write_text(FALLS)
    return f"{path}:make"


def test_the_benchmark_bar_counts_envs_x_controllers_x_episodes_from_the_done_ones(
    tmp_path, bars, capfd
):
    falls = _falling(tmp_path)
    out = tmp_path / "bench"
    args = ["benchmark", "--env", "wipcart/ObserverTest-v2,wipcart/PushCartRamp-v2"]
    args += ["--controllers", f"a={falls},b={falls}", "--workers", "1", "--out", str(out)]
    assert main([*args, "--episodes", "3"]) == 0
    assert [(b.desc, b.initial, b.n, b.total) for b in bars] == [("benchmark", 0, 12, 12)]
    # One more episode per env and controller: the resumed run's bar starts at the 12 done.
    assert main([*args, "--episodes", "4"]) == 0
    assert [(b.initial, b.n, b.total) for b in bars[1:]] == [(12, 16, 16)]
    capfd.readouterr()
    assert main([*args, "--episodes", "5", "--no-progress"]) == 0
    assert len(bars) == 2 and capfd.readouterr().err == ""
    assert len(read_csv(out / "episodes.csv")) == 20  # the flag silences the bar, not the run


def test_the_robustness_grid_has_one_bar_over_every_episode_of_every_cell(tmp_path, bars, capfd):
    falls = _falling(tmp_path)
    args = ["robustness", "--env", "wipcart/ObserverTest-v2"]
    args += ["--controllers", f"a={falls},b={falls}", "--noise-scales", "0", "--delays", "0,1"]
    args += ["--workers", "1", "--out", str(tmp_path / "grid")]
    # 1 x 2 cells x 2 controllers x 2 episodes; the cells' benchmarks count on it, no bar
    # of their own.
    assert main([*args, "--episodes", "2"]) == 0
    assert [(b.desc, b.n, b.total) for b in bars] == [("robustness", 8, 8)]
    capfd.readouterr()
    assert main([*args, "--episodes", "3", "--no-progress"]) == 0  # 4 more episodes
    assert len(bars) == 1 and capfd.readouterr().err == ""
    table = (tmp_path / "grid" / "robustness.md").read_text()
    assert "### wipcart/ObserverTest-v2: `a`" in table  # a LABEL=SPEC row is named LABEL


def test_a_bar_without_tqdm_or_disabled_is_silent_and_still_counts(monkeypatch, capfd):
    for enabled in (True, False):
        with monkeypatch.context() as m:
            if enabled:
                m.setitem(sys.modules, "tqdm", None)  # as if the train extra were missing
            with progress_bar(5, unit="episode", desc="x", enabled=enabled, initial=2) as bar:
                bar.update(3)
                bar.set_postfix_str("0 failed")
        assert (bar.n, bar.total) == (5, 5)
    assert capfd.readouterr().err == ""
