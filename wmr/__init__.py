"""wmr-runtime, installed under one name.

The package's parts are the checkout's top-level folders, mapped by pyproject.toml:
``wmr.control`` (control/: the pure control law, plant model and estimator), ``wmr.drivers``
(drivers/: device protocols, drivers, the simulated devices), ``wmr.runtime`` (runtime/: the loop
process and its tools) and ``wmr.configs`` (configs/: the shipped configuration files).
``python -m wmr`` is the ``wmr`` command.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("wmr-runtime")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+source"
