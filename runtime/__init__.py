"""The loop process: configuration, scheduler, tick pipeline, safety supervisor, telemetry, CLI."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("wmr-runtime")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+source"
