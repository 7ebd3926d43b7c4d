"""The README's links and images resolve to files git tracks, so a fresh clone shows them."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")


def _tracked() -> set[str]:
    try:
        out = subprocess.run(
            ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True, timeout=30
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return set(out.splitlines())


@pytest.mark.parametrize(
    "doc",
    ["README.md", "docs/design.md", "docs/experiments.md", "docs/physics.md", "examples/README.md"],
)
def test_every_relative_link_and_image_is_tracked_by_git(doc):
    tracked = _tracked()
    links = [m for m in LINK.findall((ROOT / doc).read_text()) if "://" not in m]
    assert links or doc != "README.md"
    base = (ROOT / doc).parent
    missing = []
    for link in links:
        target = (base / link).resolve().relative_to(ROOT).as_posix()
        if target not in tracked and not any(t.startswith(target + "/") for t in tracked):
            missing.append(link)
    assert not missing, f"{doc} links to files git does not track: {missing}"


def test_ci_runs_the_readmes_install_and_test_commands():
    block = (ROOT / "README.md").read_text().split("```bash\n", 1)[1].split("```", 1)[0]
    install, test = (line.split("#")[0].strip() for line in block.splitlines()[:2])
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert install.startswith("python -m pip install") and install in ci
    assert test.startswith("python -m pytest") and test in ci


def test_committed_leaderboards_regenerate_from_a_path_inside_the_clone():
    boards = sorted(ROOT.glob("docs/sweeps/*/leaderboard.md"))
    assert boards
    for md in boards:
        line = md.read_text().splitlines()[2]
        assert re.fullmatch(r"Regenerate with `wipcart leaderboard runs/sweeps/\w+`\.", line), md
