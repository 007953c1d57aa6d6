"""The ``robot`` and ``controller`` sections (shared by scenarios and the runtime config) and the factory.

The paper's values are the defaults: Table 1 for the robot, Section 5 for the gains. What the paper
does not give is ours and documented in docs/model.md: observer bandwidth 20 rad/s (linear ESO,
exact discretisation), eta = 0.5, mu_hat in [0, 5], PI tuned for w_n = 10 rad/s, damping 1.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

from wmr.control.asmc import AsmcController, AsmcGains, Switching
from wmr.control.controller import TrackingController
from wmr.control.eso import FalEso, LinearEso, ObserverUnstable, make_eso
from wmr.control.params import PAPER_ROBOT, KinematicGains, RobotParams
from wmr.control.pi import PiController, PiGains
from wmr.control.slip_asmc import SlipAsmcController, SlipCompensation
from wmr.drivers.settings import setting, subsection
from wmr.runtime.config.sections import build, declare, key
from wmr.runtime.config.tools import ConfigError, Section

CONTROLLER_KINDS = ("asmc", "eso-asmc", "pi", "slip-asmc")

#: Outside the paper's study (its scenarios set the paper's values explicitly): a tanh boundary layer
#: instead of sign, anti-windup, and an adaptive gain that can come down (docs/model.md, "Defaults").
DEFAULT_ASMC = AsmcGains(switching=Switching.TANH, leakage_per_s=0.5, anti_windup=True)


ROBOT = declare(
    RobotParams,
    mass_kg=key(gt=0.0, unit="kg"),
    inertia_kgm2=key(gt=0.0, unit="kg m^2"),
    wheel_inertia_kgm2=key(min=0.0, unit="kg m^2"),
    wheel_radius_m=key(gt=0.0, max=2.0, unit="m"),
    half_track_m=key(gt=0.0, max=5.0, unit="m"),
    centroid_offset_m=key(min=0.0, max=5.0, unit="m"),
)


def parse_robot(sec: Section, base: RobotParams = PAPER_ROBOT) -> RobotParams:
    """The ``robot`` section (or a plant's ``params``); defaults from ``base``."""
    return build(ROBOT, sec, base)


# wmr.control's gains are plain dataclasses (control imports only itself and numpy): their keys'
# bounds are declared here, their defaults are the classes' (or DEFAULT_ASMC's). ``live``: an
# operator may change it while the loop runs (``wmr cmd ROBOT gains K=V``, runtime/loop/live_changes.py).
KINEMATIC = declare(
    KinematicGains, k1=key(gt=0.0, live=True), k2=key(gt=0.0, live=True), k3=key(gt=0.0, live=True)
)
_GAIN, _RATE = key(gt=0.0, live=True), key(min=0.0, live=True)
ASMC = declare(
    AsmcGains,
    DEFAULT_ASMC,
    switching=key(live=True),
    lambda_v=_GAIN,
    lambda_w=_GAIN,
    mu_v=_RATE,
    mu_w=_RATE,
    eta=_RATE,
    mu_min=_RATE,
    mu_max=_RATE,
    boundary_layer=_GAIN,
    integral_limit=_RATE,
    leakage_per_s=key(min=0.0, unit="1/s"),
    anti_windup=key(),
)
SLIP_COMPENSATION = declare(SlipCompensation, **{f.name: key(min=0.0) for f in fields(SlipCompensation)})


@dataclass(frozen=True, slots=True)
class ObserverConfig:
    kind: str = setting("linear", choices=("linear", "fal"))
    bandwidth_radps: float = setting(20.0, unit="rad/s", gt=0.0, live=True)
    alpha: float = setting(0.5, gt=0.0, max=1.0, live=True)
    sigma: float = setting(0.01, gt=0.0, live=True)


@dataclass(frozen=True, slots=True)
class PiConfig:
    natural_freq_radps: float = setting(10.0, unit="rad/s", gt=0.0, live=True)
    damping: float = setting(1.0, gt=0.0, live=True)
    torque_limit_nm: float = setting(50.0, unit="N m", gt=0.0, live=True)


@dataclass(frozen=True, slots=True)
class SlipConfig:
    """slip-asmc: its observer bandwidth (the fast disturbance channel) and the slip compensation."""

    observer_bandwidth_radps: float = setting(100.0, unit="rad/s", gt=0.0)
    # Its own boundary layer: the wider tanh takes the chatter its noisier inputs would add (the
    # paper's controllers keep controller.asmc.boundary_layer).
    boundary_layer: float = setting(0.2, gt=0.0)
    # Its keys sit in controller.slip itself.
    compensation: SlipCompensation = subsection(SlipCompensation, inline=True, spec=SLIP_COMPENSATION)


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    kind: str = setting("eso-asmc", choices=CONTROLLER_KINDS)
    kinematic: KinematicGains = subsection(KinematicGains, spec=KINEMATIC)
    asmc: AsmcGains = subsection(lambda: DEFAULT_ASMC, spec=ASMC)
    observer: ObserverConfig = subsection(ObserverConfig)
    pi: PiConfig = subsection(PiConfig)
    slip: SlipConfig = subsection(SlipConfig)


def parse_controller(sec: Section, default_kind: str = "eso-asmc") -> ControllerConfig:
    return build(ControllerConfig, sec, ControllerConfig(kind=default_kind))


def check_observer_rate(cfg: ControllerConfig, dt_s: float, path: str) -> None:
    """Reject an observer that is unstable at this loop period (only the fal form has a limit)."""
    if cfg.kind != "eso-asmc" or cfg.observer.kind != "fal":
        return
    try:
        FalEso(cfg.observer.bandwidth_radps, cfg.observer.alpha, cfg.observer.sigma).check_stable(dt_s)
    except ObserverUnstable as exc:
        raise ConfigError(path, str(exc)) from None


def build_controller(
    cfg: ControllerConfig, model: RobotParams, kind: str | None = None
) -> TrackingController:
    """The controller of ``kind`` (default cfg.kind) on the nominal model."""
    kind = kind or cfg.kind
    if kind == "pi":
        pc = cfg.pi
        gains = PiGains.from_bandwidth(model, pc.natural_freq_radps, pc.damping, pc.torque_limit_nm)
        return PiController(model, cfg.kinematic, gains)
    if kind == "asmc":
        return AsmcController(model, cfg.kinematic, cfg.asmc)
    if kind == "eso-asmc":
        o = cfg.observer
        observers = (
            make_eso(o.kind, o.bandwidth_radps, o.alpha, o.sigma),
            make_eso(o.kind, o.bandwidth_radps, o.alpha, o.sigma),
        )
        return AsmcController(model, cfg.kinematic, cfg.asmc, observers)
    if kind == "slip-asmc":
        bw = cfg.slip.observer_bandwidth_radps
        sliding = replace(cfg.asmc, boundary_layer=cfg.slip.boundary_layer)
        return SlipAsmcController(
            model, cfg.kinematic, sliding, (LinearEso(bw), LinearEso(bw)), cfg.slip.compensation
        )
    raise ValueError(f"unknown controller kind {kind!r}; expected one of {', '.join(CONTROLLER_KINDS)}")
