"""The drivers' exception tree. Foreign errors (OSError, can.CanError, serial.SerialException) are
wrapped with ``raise ... from`` so the runtime handles one family."""

from __future__ import annotations


class DriverError(Exception):
    """Any driver problem."""


class DriverConfigError(DriverError):
    """A backend was given settings it cannot use (unknown backend, bad parameter)."""


class DriverOpenError(DriverError):
    """A device could not be opened (missing port, bus down, permission)."""


class DriverTimeout(DriverError):
    """A device did not answer in time (start-up handshake, SDO, acknowledgement)."""


class DriverFault(DriverError):
    """A device reports a fault (drive EMCY, fault state) or went silent."""
