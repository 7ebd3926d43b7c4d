"""The tutorials (docs/tutorials/) run as written, so that they cannot rot.

Each page runs in a fresh folder, as a reader would run it: a fenced block with a title
(```` ```python title="mylab_envs.py" ````) is a file the reader saves, written there; every
other ``python`` block runs, in order, in one namespace per page; every line of a ``bash``
block is a ``wipcart`` command (``PYTHONPATH=.`` may precede it), run through
:func:`wipcart.cli.main`, which must exit 0. Then each test checks what its page says the
reader gets. The pages show smoke budgets (and say what a result needs): each runs in about
a minute."""

from __future__ import annotations

import csv
import json
import re
import shlex
import shutil
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest

from wipcart.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAGES = ROOT / "docs" / "tutorials"
FENCE = re.compile(r'^```(\w+)(?:[ \t]+title="([^"]+)")?[ \t]*\n(.*?)^```[ \t]*$', re.M | re.S)
TESTED = ("residual_on_your_base.md", "add_a_scenario.md", "leaderboard_row.md")


def blocks(page: str) -> list[tuple[str, str, str]]:
    """``(language, title, code)`` of each fenced block of the page, in order."""
    return FENCE.findall((PAGES / page).read_text())


def commands(code: str) -> list[list[str]]:
    """The words of each command of a bash block (continued lines joined, comments dropped)."""
    lines = code.replace("\\\n", " ").splitlines()
    return [words for line in lines if (words := shlex.split(line, comments=True))]


def run_page(page: str, folder: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """Run ``page`` in ``folder``; return the namespace of its Python blocks. What it
    registered with Gymnasium and the modules it imported from ``folder`` are undone."""
    monkeypatch.chdir(folder)
    monkeypatch.syspath_prepend(str(folder))  # `python` puts its working folder first
    ids, modules = set(gym.registry), set(sys.modules)
    namespace: dict[str, Any] = {"__name__": "__tutorial__"}
    try:
        for i, (language, title, code) in enumerate(blocks(page)):
            if title:
                (folder / title).write_text(code)
            elif language == "python":
                exec(compile(code, f"{page}, block {i}", "exec"), namespace)
            elif language == "bash":
                for words in commands(code):
                    _run_command(words, folder, monkeypatch)
    finally:
        for env_id in set(gym.registry) - ids:
            del gym.registry[env_id]
        for name in set(sys.modules) - modules:
            if str(folder) in str(getattr(sys.modules[name], "__file__", None) or ""):
                del sys.modules[name]
    return namespace


def _run_command(words: list[str], folder: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    if words[0] == "PYTHONPATH=.":
        monkeypatch.setenv("PYTHONPATH", str(folder))  # and on sys.path: run_page's
        words = words[1:]
    assert words[0] == "wipcart", f"not a wipcart command: {shlex.join(words)}"
    assert main(words[1:]) == 0, shlex.join(words)


def _episodes(out: Path) -> list[dict[str, str]]:
    with open(out / "episodes.csv", newline="") as fh:
        return sorted(csv.DictReader(fh), key=lambda r: (r["env_id"], int(r["episode"])))


def _rms(rows: list[dict[str, str]], **where: str) -> list[float]:
    return [
        float(r["rms_tracking_error_m"])
        for r in rows
        if all(r[key] == value for key, value in where.items())
    ]


def test_every_tutorial_is_run_here_and_listed_on_the_index():
    pages = {p.name for p in PAGES.glob("*.md")} - {"index.md"}
    assert pages == set(TESTED)
    index = (PAGES / "index.md").read_text()
    assert all(f"]({page})" in index for page in TESTED)
    for page in TESTED:  # each page has something to run, and only wipcart commands
        assert blocks(page)
        for language, _, code in blocks(page):
            if language == "bash":
                runs = [w[1:] if w[0] == "PYTHONPATH=." else w for w in commands(code)]
                assert all(words[0] == "wipcart" for words in runs), page


def test_train_a_residual_on_your_own_base(tmp_path, monkeypatch):
    (tmp_path / "examples").mkdir()  # the clone's folder: its examples/ beside runs/
    example = tmp_path / "examples" / "my_controller.py"
    shutil.copy(ROOT / "examples" / "my_controller.py", example)
    namespace = run_page("residual_on_your_base.md", tmp_path, monkeypatch)
    run = tmp_path / "runs" / "lqi_residual"
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["base"] == f"{example.resolve()}:make"  # found from any folder
    assert (manifest["include_signals"], manifest["signals"]) == (False, [])
    base = namespace["policy"].composer.base.controller
    assert type(base).__module__ == "wipcart_external_my_controller"  # the file's, rebuilt
    rows = _episodes(tmp_path / "runs" / "bench_lqi_residual")
    lqi = _rms(rows, controller="my_controller.make")
    residual = _rms(rows, controller="lqi_residual")
    assert len(lqi) == len(residual) == len(_rms(rows, controller="lqr_dob_ff")) == 2
    if manifest["selected"]["timesteps"] == 0:  # the zero residual: the base, to the digit
        assert residual == lqi
    else:
        assert residual != lqi
    summary = (tmp_path / "runs" / "bench_lqi_residual" / "summary.md").read_text()
    assert "| `lqi_residual` |" in summary and "| `my_controller.make` |" in summary


def test_add_a_scenario(tmp_path, monkeypatch, capsys):
    namespace = run_page("add_a_scenario.md", tmp_path, monkeypatch)
    listed = "mylab/SteepRamp-v2  your own: scenario push_cart_ramp, version 2"
    assert listed in capsys.readouterr().out.splitlines()  # what section 4 says it prints
    assert namespace["env"].spec.id == "mylab/SteepRamp-v2"
    assert namespace["info"]["params"]["ramp_slope_deg"] == 14.0
    rows = _episodes(tmp_path / "runs" / "steep_ramp")
    own, preset = "mylab_envs:mylab/SteepRamp-v2", "wipcart/PushCartRamp-v2"
    slopes = {(r["env_id"], float(r["param_ramp_slope_deg"])) for r in rows}
    assert slopes == {(own, 14.0), (preset, 10.0)}
    for controller in ("lqr_dob_ff", "lqr"):
        steep = _rms(rows, env_id=own, controller=controller)
        assert len(steep) == 2 and steep != _rms(rows, env_id=preset, controller=controller)
    assert "mylab/SteepRamp-v2" not in gym.registry  # the page's registration was undone


def test_add_a_row_to_the_leaderboard_from_a_sweep(tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    try:
        run_page("leaderboard_row.md", tmp_path, monkeypatch)
    finally:
        if ray.is_initialized():
            ray.shutdown()
    out = tmp_path / "runs" / "sweeps" / "my_method"
    board = json.loads((out / "leaderboard" / "leaderboard.json").read_text())
    table = board["splits"]["test"]["scenarios"]["wipcart/PullCart-v2"]
    assert set(table) == {"residual_preview", "lqr_dob_ff"}
    row = table["residual_preview"]
    assert (row["seeds"], row["training_seeds"]) == (1, [0])
    assert "vs_reference" in row  # paired with lqr_dob_ff on the same episodes
    assert "| residual_preview |" in (out / "leaderboard" / "leaderboard.md").read_text()
    job = out / "jobs" / "PullCart-v2__residual_preview__seed0" / "train" / "residual_preview"
    assert json.loads((job / "manifest.json").read_text())["preview_s"] == [0.2, 0.4, 0.8]
