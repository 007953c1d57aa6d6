"""The loop process and its tools: configuration, the loop, safety, telemetry, recording, simulation, CLI."""

from wmr import __version__

__all__ = ["__version__"]
