"""Print the packages whose release differs between two pip requirement files (a lock and
``pip freeze``), by canonical name: ``python tools/compare_releases.py LOCK FREEZE``."""

from __future__ import annotations

import re
import sys
from pathlib import Path


def releases(path: Path) -> dict[str, str]:
    """``{canonical name: version}`` of every ``name==version`` line of a requirements file."""
    pins = {}
    for line in path.read_text().splitlines():
        match = re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)", line)
        if match:
            pins[re.sub(r"[-_.]+", "-", match[1]).lower()] = match[2]
    return pins


def main(lock: str, other: str) -> None:
    old, new = releases(Path(lock)), releases(Path(other))
    new.pop("pip", None)  # the installer itself: the lock does not pin it
    moved = sorted(name for name in old.keys() | new.keys() if old.get(name) != new.get(name))
    print(f"{len(moved)} of {len(old.keys() | new.keys())} packages differ from {lock}:")
    for name in moved:
        print(f"  {name}: {old.get(name, '-')} -> {new.get(name, '-')}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print("usage: python tools/compare_releases.py LOCK FREEZE", file=sys.stderr)
        sys.exit(2)
    main(*sys.argv[1:3])
