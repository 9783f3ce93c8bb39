"""The package's version, from its installed metadata."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("shipgrid")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0+unknown"
