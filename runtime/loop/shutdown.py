"""The runtime's shutdown steps: every one attempted, whatever an earlier one raised.

An Exception in a step is logged (``level=error event=<step>_failed``) and the shutdown goes on: a
drive that refused its zero torque is still disabled, a driver whose deactivate failed is still
closed. Anything else (KeyboardInterrupt, SystemExit) waits until every step is done and is then
re-raised: an interruption never cuts the shutdown short.
"""

from __future__ import annotations

from collections.abc import Callable

from wmr.drivers.interfaces import DriverSet
from wmr.runtime.log import Log


class Steps:
    """Run shutdown steps; ``done()`` re-raises the first non-Exception one of them raised."""

    def __init__(self, log: Log | None = None) -> None:
        self.pending: list[BaseException] = []
        self.log = log if log is not None else Log()

    def attempt(self, event: str, what: str, step: Callable[[], object]) -> None:
        try:
            step()
        except Exception as exc:
            self.log("error", event, driver=what, error=f"{type(exc).__name__}: {exc}")
        except BaseException as exc:  # KeyboardInterrupt, SystemExit: re-raised once the shutdown is done
            self.pending.append(exc)

    def done(self) -> None:
        if self.pending:
            raise self.pending[0]


def stop_drivers(steps: Steps, ds: DriverSet, now_s: float) -> None:
    """Zero torque written, then every driver deactivated, then every driver closed."""
    drives = ds.drives

    def zero_torque() -> None:
        drives.command(0.0, 0.0)
        drives.write(now_s)

    steps.attempt("shutdown_write_failed", "drives", zero_torque)
    for d in ds.all():
        steps.attempt("deactivate_failed", d.name, d.deactivate)
    for d in ds.all():
        steps.attempt("close_failed", d.name, d.close)
