#!/usr/bin/env bash
# The newest-releases check: install the newest releases that pyproject.toml's ranges admit,
# without the lock, then run the test suite, the physics drift test among it. Run it before
# every change of constraints.txt or of the ranges, and write what it found in the note: a
# release that fails a test either gets an upper bound in pyproject.toml or a fix.
#
#   tools/newest.sh [pytest arguments]      # e.g. tools/newest.sh -x -q
#
# torch alone stays at the lock's CPU build (a newer torch on PyPI is a multi-GB CUDA build).
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${NEWEST_VENV:-/tmp/wipcart-newest-venv}"
rm -rf "$venv"
python3 -m venv "$venv"
# shellcheck disable=SC1091
. "$venv/bin/activate"
python -m pip install --quiet --upgrade pip
torch_pin=$(grep -E '^torch==' constraints.txt)
# The CPU build's page, as tools/lock.sh finds it (pip's own find-links setting wins).
find_links="${TORCH_FIND_LINKS:-${PIP_FIND_LINKS:-https://download.pytorch.org/whl/cpu/torch/}}"
python -m pip install --quiet --upgrade --upgrade-strategy eager --find-links "$find_links" \
    "$torch_pin" -e ".[all,dev]"
# --all: setuptools and pip too, as the lock lists them.
python -m pip freeze --all --exclude-editable > "$venv/newest.txt"
python tools/compare_releases.py constraints.txt "$venv/newest.txt"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
python -m pytest -n 2 "$@"
