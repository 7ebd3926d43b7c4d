"""The installed package's version, for manifests, result files and ``--version``."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("wipcart")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"
