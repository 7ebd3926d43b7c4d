#!/usr/bin/env bash
# Regenerate constraints.txt, the lock of the README's install: every package of
# `pip install -e ".[all,dev]"` at one release, resolved by uv from pyproject.toml's ranges
# around the deliberate pins of constraints.in. Run the newest-releases check
# (tools/newest.sh) first, and commit the lock with the tables it was tested with.
#
# The CPU build of torch comes from TORCH_FIND_LINKS (a folder or a page of wheels): by
# default pip's own find-links setting where the machine has one, else PyTorch's CPU page.
set -euo pipefail
cd "$(dirname "$0")/.."
command -v uv >/dev/null || { echo "tools/lock.sh needs uv: pip install uv" >&2; exit 2; }
find_links="${TORCH_FIND_LINKS:-${PIP_FIND_LINKS:-https://download.pytorch.org/whl/cpu/torch/}}"
uv pip compile pyproject.toml --extra all --extra dev \
    --constraint constraints.in \
    --find-links "$find_links" \
    --python-version 3.11 \
    --no-header \
    --quiet \
    --output-file constraints.txt.new
{
    echo "# The lock of the README's install: every package at the release the committed tables"
    echo "# and the test suite were run with (Python 3.11, Linux x86_64). Do not edit: the"
    echo "# deliberate pins are in constraints.in; regenerate with tools/lock.sh."
    cat constraints.txt.new
} > constraints.txt
rm constraints.txt.new
echo "constraints.txt: $(grep -cE '^[A-Za-z0-9]' constraints.txt) packages pinned"
