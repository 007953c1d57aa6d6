"""The ports of a robot from its configuration: its devices (and the simulated robot behind fakes).

The composition root of ``wmr run``, scenarios, benchmarks and tests: the loop itself never builds a
device or a simulated world. ``sim_host(cfg)`` makes the simulated robot of a config with a ``sim``
section (tools that script it, like scenario events, keep it); ``robot_ports(cfg, ...)`` the ports.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from wmr.drivers.devices import Devices, build_devices
from wmr.runtime.loop.ports import Ports

if TYPE_CHECKING:
    from wmr.drivers.sim.host import SimHost
    from wmr.drivers.transport import TransportFactory
    from wmr.runtime.config.runtime_config import RuntimeConfig
    from wmr.runtime.loop.clock import VirtualClock


def sim_host(cfg: RuntimeConfig) -> SimHost | None:
    """The simulated robot of ``cfg.sim`` at its initial state (None for a real robot)."""
    s = cfg.sim
    if s is None:
        return None
    from wmr.drivers.sim.host import SimHost
    from wmr.drivers.sim.world import SimWorld

    world = SimWorld(s.plant, s.slip)
    world.reset(*s.initial_pose, *s.initial_velocity)
    return SimHost(world, can_interface=s.can_interface, can_channel=s.can_channel)


def robot_ports(
    cfg: RuntimeConfig,
    *,
    transports: TransportFactory | None = None,
    sim: SimHost | None = None,
    **kwargs: Any,
) -> Ports:
    """Ports for ``cfg``: devices built from its drivers section through ``transports`` (the real
    devices when None) on ``sim`` (made from ``cfg.sim`` when None); ``kwargs`` are Ports fields."""

    def devices() -> Devices:
        host = sim if sim is not None else sim_host(cfg)
        return build_devices(cfg.drivers, transports=transports, sim=host)

    return Ports(devices, **kwargs)


def virtual_time_ports(cfg: RuntimeConfig, host: SimHost | None, clock: VirtualClock, **kwargs: Any) -> Ports:
    """Ports for a run of ``cfg`` on a virtual clock (scenarios, benchmarks, tests): time jumps to each
    deadline instead of sleeping, nothing is told to systemd; ``host`` the simulated robot to run on
    (None: made from ``cfg.sim``), ``kwargs`` other Ports fields."""
    from wmr.runtime.loop.sdnotify import SdNotifier

    return robot_ports(
        cfg, sim=host, notifier=SdNotifier(None), clock=clock, sleep_until=clock.sleep_until, **kwargs
    )
