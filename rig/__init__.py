"""The rig: composes plant/ and controllers/ and owns all I/O (CAN, clock, logs, CLI)."""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("empact-rig")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+source"
