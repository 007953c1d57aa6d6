"""The ``robot`` and ``controller`` sections (shared by scenarios and the runtime config) and the factory.

The paper's values are the defaults: Table 1 for the robot, Section 5 for the gains. What the paper
does not give is ours and documented in docs/model.md: observer bandwidth 20 rad/s (linear ESO,
exact discretisation), eta = 0.5, mu_hat in [0, 5], PI tuned for w_n = 10 rad/s, damping 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

from wmr.control.asmc import AsmcController, AsmcGains, Switching
from wmr.control.eso import FalEso, LinearEso, ObserverUnstable, make_eso
from wmr.control.params import PAPER_ROBOT, KinematicGains, RobotParams
from wmr.control.pi import PiController, PiGains
from wmr.control.simulation import TrackingController
from wmr.control.slip_asmc import SlipAsmcController, SlipCompensation
from wmr.runtime.config.tools import ConfigError, Section

CONTROLLER_KINDS = ("asmc", "eso-asmc", "pi", "slip-asmc")

#: Outside the paper's study (its scenarios set the paper's values explicitly): a tanh boundary layer
#: instead of sign, anti-windup, and an adaptive gain that can come down (docs/model.md, "Defaults").
DEFAULT_ASMC = AsmcGains(switching=Switching.TANH, leakage_per_s=0.5, anti_windup=True)


def parse_robot(sec: Section, base: RobotParams = PAPER_ROBOT) -> RobotParams:
    p = RobotParams(
        mass_kg=sec.get_float("mass_kg", base.mass_kg, gt=0.0, unit="kg"),
        inertia_kgm2=sec.get_float("inertia_kgm2", base.inertia_kgm2, gt=0.0, unit="kg m^2"),
        wheel_inertia_kgm2=sec.get_float(
            "wheel_inertia_kgm2", base.wheel_inertia_kgm2, min=0.0, unit="kg m^2"
        ),
        wheel_radius_m=sec.get_float("wheel_radius_m", base.wheel_radius_m, gt=0.0, max=2.0, unit="m"),
        half_track_m=sec.get_float("half_track_m", base.half_track_m, gt=0.0, max=5.0, unit="m"),
        centroid_offset_m=sec.get_float(
            "centroid_offset_m", base.centroid_offset_m, min=0.0, max=5.0, unit="m"
        ),
    )
    sec.finish()
    return p


@dataclass(frozen=True, slots=True)
class ObserverConfig:
    kind: str = "linear"
    bandwidth_radps: float = 20.0
    alpha: float = 0.5
    sigma: float = 0.01


@dataclass(frozen=True, slots=True)
class PiConfig:
    natural_freq_radps: float = 10.0
    damping: float = 1.0
    torque_limit_nm: float = 50.0


@dataclass(frozen=True, slots=True)
class SlipConfig:
    """slip-asmc: its observer bandwidth (the fast disturbance channel) and the slip compensation."""

    observer_bandwidth_radps: float = 100.0
    # Its own boundary layer: the wider tanh takes the chatter its noisier inputs would add (the
    # paper's controllers keep controller.asmc.boundary_layer).
    boundary_layer: float = 0.2
    compensation: SlipCompensation = field(default_factory=SlipCompensation)


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    kind: str = "eso-asmc"
    kinematic: KinematicGains = field(default_factory=KinematicGains)
    asmc: AsmcGains = field(default_factory=lambda: DEFAULT_ASMC)
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    pi: PiConfig = field(default_factory=PiConfig)
    slip: SlipConfig = field(default_factory=SlipConfig)


def parse_controller(sec: Section, default_kind: str = "eso-asmc") -> ControllerConfig:
    kind = sec.get_str("kind", default_kind, choices=CONTROLLER_KINDS)
    k = sec.section("kinematic")
    kin = KinematicGains(
        k1=k.get_float("k1", 1.0, gt=0.0),
        k2=k.get_float("k2", 1.5, gt=0.0),
        k3=k.get_float("k3", 2.2, gt=0.0),
    )
    k.finish()
    a = sec.section("asmc")
    d = DEFAULT_ASMC
    sw = a.get_str("switching", d.switching.value, choices=[s.value for s in Switching])
    try:
        asmc = AsmcGains(
            lambda_v=a.get_float("lambda_v", d.lambda_v, gt=0.0),
            lambda_w=a.get_float("lambda_w", d.lambda_w, gt=0.0),
            mu_v=a.get_float("mu_v", d.mu_v, min=0.0),
            mu_w=a.get_float("mu_w", d.mu_w, min=0.0),
            eta=a.get_float("eta", d.eta, min=0.0),
            mu_min=a.get_float("mu_min", d.mu_min, min=0.0),
            mu_max=a.get_float("mu_max", d.mu_max, min=0.0),
            switching=Switching(sw),
            boundary_layer=a.get_float("boundary_layer", d.boundary_layer, gt=0.0),
            integral_limit=a.get_float("integral_limit", d.integral_limit, min=0.0),
            leakage_per_s=a.get_float("leakage_per_s", d.leakage_per_s, min=0.0, unit="1/s"),
            anti_windup=a.get_bool("anti_windup", d.anti_windup),
        )
    except ValueError as exc:
        raise ConfigError(a.path, str(exc)) from None
    a.finish()
    o = sec.section("observer")
    obs = ObserverConfig(
        kind=o.get_str("kind", "linear", choices=("linear", "fal")),
        bandwidth_radps=o.get_float("bandwidth_radps", 20.0, gt=0.0, unit="rad/s"),
        alpha=o.get_float("alpha", 0.5, gt=0.0, max=1.0),
        sigma=o.get_float("sigma", 0.01, gt=0.0),
    )
    o.finish()
    p = sec.section("pi")
    pi = PiConfig(
        natural_freq_radps=p.get_float("natural_freq_radps", 10.0, gt=0.0, unit="rad/s"),
        damping=p.get_float("damping", 1.0, gt=0.0),
        torque_limit_nm=p.get_float("torque_limit_nm", 50.0, gt=0.0, unit="N m"),
    )
    p.finish()
    slip = _parse_slip(sec.section("slip"))
    sec.finish()
    return ControllerConfig(kind, kin, asmc, obs, pi, slip)


def _parse_slip(sec: Section) -> SlipConfig:
    d = SlipCompensation()
    base = SlipConfig()
    bw = sec.get_float("observer_bandwidth_radps", base.observer_bandwidth_radps, gt=0.0, unit="rad/s")
    phi = sec.get_float("boundary_layer", base.boundary_layer, gt=0.0)
    try:
        comp = SlipCompensation(
            **{
                f.name: sec.get_bool(f.name, getattr(d, f.name))
                if isinstance(getattr(d, f.name), bool)
                else sec.get_float(f.name, getattr(d, f.name), min=0.0)
                for f in fields(SlipCompensation)
            }
        )
    except ValueError as exc:
        raise ConfigError(sec.path, str(exc)) from None
    sec.finish()
    return SlipConfig(bw, phi, comp)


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
