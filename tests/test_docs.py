"""The README and the documentation site: their links and images resolve to files git tracks,
so a fresh clone shows them, and the site builds with mkdocs' strict checks."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")
DOCS = ROOT / "docs"
PAGES = sorted(p.relative_to(ROOT).as_posix() for p in DOCS.rglob("*.md"))
README_MAX_LINES = 300


def _tracked() -> set[str]:
    try:
        out = subprocess.run(
            ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True, timeout=30
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return set(out.splitlines())


@pytest.mark.parametrize("doc", ["README.md", "examples/README.md", *PAGES])
def test_every_relative_link_and_image_is_tracked_by_git(doc):
    tracked = _tracked()
    links = [m for m in LINK.findall((ROOT / doc).read_text()) if "://" not in m]
    assert links or doc != "README.md"
    base = (ROOT / doc).parent
    missing, outside = [], []
    for link in links:
        target = (base / link).resolve()
        rel = target.relative_to(ROOT).as_posix()
        if rel not in tracked and not any(t.startswith(rel + "/") for t in tracked):
            missing.append(link)
        if doc.startswith("docs/") and not target.is_relative_to(DOCS):
            outside.append(link)  # the site holds docs/ only: a code span names such a file
    assert not missing, f"{doc} links to files git does not track: {missing}"
    assert not outside, f"{doc} links outside docs/, which the site cannot resolve: {outside}"


def test_the_readme_is_read_in_five_minutes():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines"


def test_ci_runs_the_readmes_install_and_test_commands():
    block = (ROOT / "README.md").read_text().split("```bash\n", 1)[1].split("```", 1)[0]
    install, test = (line.split("#")[0].strip() for line in block.splitlines()[:2])
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert install.startswith("python -m pip install") and install in ci
    assert test.startswith("python -m pytest") and test in ci


def test_committed_leaderboards_regenerate_from_a_path_inside_the_clone():
    boards = sorted(ROOT.glob("docs/*/sweeps/*/leaderboard.md"))
    assert boards
    for md in boards:
        line = md.read_text().splitlines()[2]
        assert re.fullmatch(r"Regenerate with `wipcart leaderboard runs/sweeps/\w+`\.", line), md


@pytest.mark.skipif(
    importlib.util.find_spec("mkdocs") is None,
    reason='mkdocs is not installed: pip install -c constraints.txt -e ".[docs]"',
)
def test_the_site_builds_strict_with_every_link_resolved(tmp_path):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    log = run.stdout + run.stderr
    assert run.returncode == 0, log
    # Logged at INFO, so strict lets them pass: a link to a file exclude_docs leaves out of
    # the site, or to a folder, is broken on the site.
    broken = [
        line
        for line in log.splitlines()
        if "excluded from the built site" in line or "unrecognized relative link" in line
    ]
    assert not broken, "\n".join(broken)
    assert (tmp_path / "index.html").is_file()
    assert (tmp_path / "api" / "envs" / "index.html").is_file()


def test_every_committed_leaderboard_is_the_table_of_its_json():
    """A leaderboard's markdown is written from its JSON: the committed pair agree, so no
    table keeps the wording (or the digits) of an older writer."""
    import json

    from wipcart.experiments.sweeps.leaderboard import leaderboard_markdown

    boards = sorted(ROOT.glob("docs/*/sweeps/*/leaderboard.json"))
    assert boards
    stale = [
        b.parent.name
        for b in boards
        if leaderboard_markdown(json.loads(b.read_text()))
        != (b.parent / "leaderboard.md").read_text()
    ]
    assert not stale, f"regenerate with `wipcart leaderboard runs/sweeps/NAME`: {stale}"


def test_the_readmes_batched_throughput_table_is_the_committed_runs():
    """The README's world steps/s are vector.json's, the run its command wrote."""
    report = json.loads((ROOT / "docs/results/throughput/vector.json").read_text())["batched"]
    loops = ("bare", "single", "sync", "async", "batched_1", "batched_2")
    readme = (ROOT / "README.md").read_text()
    for env_id, measured in report["envs"].items():
        rates = [f"{measured['world_steps_per_s'][k]:,.0f}".replace(",", " ") for k in loops]
        row = f"| {env_id.split('/')[1]} | " + " | ".join(rates) + " |"
        assert row in readme, row
