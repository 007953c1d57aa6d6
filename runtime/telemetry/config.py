"""The ``telemetry`` section of the runtime configuration and the zenoh configuration built from it.

``parse_telemetry(sec)`` reads the section through a ``Section`` (errors name the key path);
``zenoh_config(cfg, robot_id)`` builds the zenoh ``Config`` of the robot's session: mode, listen and
connect endpoints pinned (no ``[::]:0`` default listener), multicast scouting and gossip off unless
asked, mutual TLS on the links, and access control with a default of *deny* and one allow-list per
role (operators may command, viewers may read). docs/telemetry.md and docs/security.md describe both.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from wmr.drivers.settings import describe_settings, setting, subsection
from wmr.runtime.config.sections import build, read_key
from wmr.runtime.config.tools import ConfigError, Section

if TYPE_CHECKING:
    import zenoh

DEFAULT_LISTEN = ("tcp/127.0.0.1:7447",)
DEFAULT_LISTEN_TLS = ("tls/127.0.0.1:7447",)
DROP_WAIT_US = 100  # the longest a state put waits for a full zenoh queue before dropping the sample
DROP_WAIT_FRAGMENTS_US = 1000
PROTOCOLS = ("tcp", "tls", "udp", "quic", "ws", "unixsock-stream")
_ENDPOINT = re.compile(r"(?P<proto>[a-z-]+)/(?P<addr>[^\s#?]+)(?:[?#].*)?")
# A certificate common name as it appears in a subject: printable, no control characters.
_COMMON_NAME = re.compile(r"[ -~]{1,64}")


def _names(sec: Section, key: str, _default: Any = ()) -> tuple[str, ...]:
    raw = sec.get_list(key)
    out: list[str] = []
    for i, item in enumerate(raw):
        if not isinstance(item, str) or not _COMMON_NAME.fullmatch(item):
            raise ConfigError(
                f"{sec.key_path(key)}[{i}]",
                f"expected a certificate common name (1-64 characters), got {item!r}",
            )
        out.append(item)
    return tuple(out)


@dataclass(frozen=True, slots=True)
class TlsConfig:
    """TLS on every zenoh link of the robot; with ``require_client_auth`` peers must show a certificate."""

    enabled: bool = setting(False)
    ca_file: str = setting("", doc="the CA that signed the robot's and every operator's/viewer's certificate")
    cert_file: str = setting(
        "", doc="the robot's certificate (server side when listening, client side when connecting)"
    )
    key_file: str = setting("")
    require_client_auth: bool = setting(
        True, doc="mutual TLS: a peer without a certificate signed by the CA cannot connect"
    )


@dataclass(frozen=True, slots=True)
class AccessControlConfig:
    """zenoh access control on the robot's session: default deny, allow-lists by certificate common name."""

    enabled: bool = setting(False)
    operators: tuple[str, ...] = setting(
        (), parse=_names, doc="may query (and put) wmr/<id>/cmd/**, and read what viewers read"
    )
    viewers: tuple[str, ...] = setting(
        (), parse=_names, doc="may subscribe to wmr/<id>/telemetry/**, query wmr/<id>/status, see alive"
    )


@dataclass(frozen=True, slots=True)
class TelemetryConfig:
    """``telemetry``: each key's default, unit and bounds stated once (parse_telemetry sequences the
    reading, for the checks between keys)."""

    enabled: bool = setting(False)
    mode: str = setting(
        "peer",
        choices=("peer", "client"),
        doc='"peer": the robot listens (and may connect); "client": it connects to a router',
    )
    listen: tuple[str, ...] = setting(DEFAULT_LISTEN)
    connect: tuple[str, ...] = setting(())
    multicast_scouting: bool = setting(False)
    gossip: bool = setting(False)
    rate_hz: float = setting(
        50.0, unit="Hz", gt=0.0, max=2000.0, doc="state samples per second (at most the loop rate)"
    )
    tls: TlsConfig = subsection(TlsConfig)
    access_control: AccessControlConfig = subsection(AccessControlConfig)
    command_timeout_s: float = setting(
        0.5, unit="s", gt=0.0, max=10.0, doc="how long a command query waits for the loop's answer"
    )
    # Losing the operators is not a fault; with this set it is a controlled stop (TelemetryNode.link_lost).
    link_loss_stop: bool = setting(False)
    # A node that cannot open (port taken, ...) is a start-up error (exit 1); false: a warning, runs on.
    required: bool = setting(True)

    def every(self, loop_rate_hz: float) -> int:
        """Publish a state sample every N ticks of a loop at ``loop_rate_hz`` (N >= 1)."""
        return max(1, round(loop_rate_hz / self.rate_hz))

    def summary(self) -> dict[str, object]:
        return {
            "enabled": self.enabled,
            "mode": self.mode,
            "listen": list(self.listen),
            "connect": list(self.connect),
            "rate_hz": self.rate_hz,
            "tls": self.tls.enabled,
            "mutual_tls": self.tls.enabled and self.tls.require_client_auth,
            "access_control": self.access_control.enabled,
            "link_loss_stop": self.link_loss_stop,
            "required": self.required,
        }


def _endpoints(sec: Section, key: str, default: tuple[str, ...], tls: bool) -> tuple[str, ...]:
    raw: Any = sec.raw(key, list(default))
    path = sec.key_path(key)
    if not isinstance(raw, list):
        raise ConfigError(path, f"expected a list of endpoints like {DEFAULT_LISTEN[0]!r}, got {raw!r}")
    out: list[str] = []
    for i, item in enumerate(raw):
        where = f"{path}[{i}]"
        m = _ENDPOINT.fullmatch(item) if isinstance(item, str) else None
        if m is None or m.group("proto") not in PROTOCOLS:
            raise ConfigError(
                where, f"expected an endpoint <protocol>/<address> ({', '.join(PROTOCOLS)}), got {item!r}"
            )
        proto = m.group("proto")
        if tls and proto not in ("tls", "quic"):
            raise ConfigError(where, f"tls.enabled: every endpoint must be tls/ (or quic/), got {item!r}")
        if not tls and proto in ("tls", "quic"):
            raise ConfigError(where, f"a {proto}/ endpoint needs tls.enabled with certificates")
        out.append(item)
    return tuple(out)


def _file(sec: Section, key: str, base_dir: Path | None) -> str:
    value = read_key(sec, _TLS[key])
    if not value:
        raise ConfigError(sec.key_path(key), "is required when tls.enabled is true")
    p = Path(value)
    if not p.is_absolute() and base_dir is not None:
        p = base_dir / p
    if not p.is_file():
        hint = f"`wmr certs {p.parent}` makes the CA, the robot's and the operators' certificates"
        raise ConfigError(sec.key_path(key), f"file not found: {p} ({hint}; docs/security.md)")
    return str(p)


def parse_telemetry(
    sec: Section, *, loop_rate_hz: float | None = None, base_dir: Path | None = None
) -> TelemetryConfig:
    """The ``telemetry`` section. Relative certificate paths are taken from ``base_dir`` (the config's folder)."""
    top = _TELEMETRY
    enabled = read_key(sec, top["enabled"])
    mode = read_key(sec, top["mode"])
    t = sec.section("tls")
    tls_on = read_key(t, _TLS["enabled"])
    if tls_on:
        tls = TlsConfig(
            True,
            _file(t, "ca_file", base_dir),
            _file(t, "cert_file", base_dir),
            _file(t, "key_file", base_dir),
            read_key(t, _TLS["require_client_auth"]),
        )
    else:
        for key in ("ca_file", "cert_file", "key_file"):
            read_key(t, _TLS[key])
        tls = TlsConfig(require_client_auth=read_key(t, _TLS["require_client_auth"]))
    t.finish()
    listen = _endpoints(sec, "listen", DEFAULT_LISTEN_TLS if tls_on else top["listen"].default, tls_on)
    connect = _endpoints(sec, "connect", top["connect"].default, tls_on)
    if mode == "client":
        if not connect:
            raise ConfigError(sec.key_path("connect"), "mode client: the router endpoint(s) to connect to")
        if sec.has("listen") and listen:
            raise ConfigError(sec.key_path("listen"), "mode client does not listen; leave it out (or [])")
        listen = ()
    scouting = read_key(sec, top["multicast_scouting"])
    if mode == "peer" and not listen and not connect and not scouting:
        raise ConfigError(sec.key_path("listen"), "nothing to listen on or connect to (and no scouting)")
    rate = read_key(sec, top["rate_hz"])
    if loop_rate_hz is not None and rate > loop_rate_hz:
        raise ConfigError(
            sec.key_path("rate_hz"), f"expected <= loop.rate_hz = {loop_rate_hz:g} Hz, got {rate:g}"
        )
    a = sec.section("access_control")
    acl = build(AccessControlConfig, a)
    if acl.enabled and not (tls.enabled and tls.require_client_auth):
        raise ConfigError(
            a.key_path("enabled"),
            "access control matches certificate common names: it needs tls.enabled and tls.require_client_auth",
        )
    rest = {k: read_key(sec, top[k]) for k in ("gossip", "command_timeout_s", "link_loss_stop", "required")}
    sec.finish()
    return TelemetryConfig(
        enabled=enabled,
        mode=mode,
        listen=listen,
        connect=connect,
        multicast_scouting=scouting,
        rate_hz=rate,
        tls=tls,
        access_control=acl,
        **rest,
    )


_TELEMETRY = {info.name: info for info in describe_settings(TelemetryConfig)}
_TLS = {info.name: info for info in describe_settings(TlsConfig)}


# ---------------------------------------------------------------------------------------------- zenoh


def keys(robot_id: str) -> dict[str, str]:
    """Every key expression of one robot."""
    base = f"wmr/{robot_id}"
    return {
        "state": f"{base}/telemetry/state",
        "odom": f"{base}/telemetry/odom",
        "scene": f"{base}/telemetry/scene",
        "events": f"{base}/telemetry/events",
        "status": f"{base}/status",
        "alive": f"{base}/alive",
        "cmd": f"{base}/cmd/**",
    }


def operator_key(robot_id: str, who: str) -> str:
    """The liveliness token an operator's session declares while it drives ``robot_id`` (``who``: its
    zenoh id; ``*`` the robot's subscription). Under ``cmd/**``: only operators may declare it."""
    return f"wmr/{robot_id}/cmd/operator/{who}"


def access_control_rules(
    robot_id: str, operators: tuple[str, ...], viewers: tuple[str, ...]
) -> dict[str, Any]:
    """zenoh ``access_control`` for the robot's own session: default deny, two roles.

    Ingress is what a remote session may send us (declarations, queries), egress what we may send it.
    Read access is granted on ``wmr/*/...`` so a fleet viewer subscribing to ``wmr/*/telemetry/state``
    is not refused for asking wider than this robot (zenoh only applies a rule to key expressions the
    rule *includes*); this session only ever publishes its own keys, so nothing else can flow.
    Commands are granted on this robot's keys only.
    """
    base = f"wmr/{robot_id}"
    read_keys = ["wmr/*/telemetry/**", "wmr/*/status", "wmr/*/alive"]
    cmd_keys = [f"{base}/cmd/**"]
    rules = [
        {
            "id": "read-in",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": read_keys,
        },
        {
            "id": "read-out",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["put", "delete", "reply", "declare_queryable", "liveliness_token"],
            "key_exprs": read_keys,
        },
        {
            "id": "command-in",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["query", "put", "liveliness_token"],
            "key_exprs": cmd_keys,
        },
        {
            "id": "command-out",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["reply", "declare_queryable", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": cmd_keys,
        },
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    return _acl(rules, subjects, policies, operators, viewers)


def _acl(
    rules: list[dict[str, Any]],
    subjects: list[dict[str, Any]],
    policies: list[dict[str, Any]],
    operators: Sequence[str],
    viewers: Sequence[str],
) -> dict[str, Any]:
    """The access_control block: default deny; operators may read and command, viewers only read."""
    if operators:
        subjects.append({"id": "operators", "cert_common_names": list(operators)})
        policies.append(
            {
                "id": "operators",
                "rules": ["read-in", "read-out", "command-in", "command-out"],
                "subjects": ["operators"],
            }
        )
    if viewers:
        subjects.append({"id": "viewers", "cert_common_names": list(viewers)})
        policies.append({"id": "viewers", "rules": ["read-in", "read-out"], "subjects": ["viewers"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def tls_block(ca: str, cert: str | None, key: str | None, mutual: bool) -> dict[str, Any]:
    """``transport/link/tls``: the same certificate serves both directions (listening and connecting)."""
    out: dict[str, Any] = {"root_ca_certificate": ca, "enable_mtls": mutual, "verify_name_on_connect": True}
    if cert and key:
        out.update(
            listen_certificate=cert,
            listen_private_key=key,
            connect_certificate=cert,
            connect_private_key=key,
        )
    return out


def zenoh_config_dict(cfg: TelemetryConfig, robot_id: str) -> dict[str, Any]:
    """The robot session's zenoh configuration as plain data (what ``zenoh_config`` loads)."""
    out: dict[str, Any] = {
        "mode": cfg.mode,
        "listen": {"endpoints": list(cfg.listen) if cfg.mode == "peer" else []},
        "connect": {"endpoints": list(cfg.connect)},
        "scouting": {
            "multicast": {"enabled": cfg.multicast_scouting},
            "gossip": {"enabled": cfg.gossip},
        },
    }
    if cfg.mode == "peer" and cfg.connect:
        # A peer whose router is not up yet starts anyway and keeps trying (telemetry is not safety).
        out["connect"].update(
            exit_on_failure=False,
            retry={"period_init_ms": 500, "period_max_ms": 4000, "period_increase_factor": 2},
        )
    # DROP waits this long for room in a full queue before it drops (zenoh's default: 1 ms): the loop
    # must not wait, so keep it short. Events (BLOCK) are not concerned.
    drop = {"wait_before_drop": DROP_WAIT_US, "max_wait_before_drop_fragments": DROP_WAIT_FRAGMENTS_US}
    link: dict[str, Any] = {"tx": {"queue": {"congestion_control": {"drop": drop}}}}
    if cfg.tls.enabled:
        t = cfg.tls
        link["tls"] = tls_block(t.ca_file, t.cert_file, t.key_file, t.require_client_auth)
    out["transport"] = {"link": link}
    if cfg.access_control.enabled:
        a = cfg.access_control
        out["access_control"] = access_control_rules(robot_id, a.operators, a.viewers)
    return out


def zenoh_config(cfg: TelemetryConfig, robot_id: str) -> zenoh.Config:
    """The zenoh ``Config`` of the robot's session (raises zenoh.ZError when zenoh rejects it)."""
    import zenoh

    return zenoh.Config.from_json5(json.dumps(zenoh_config_dict(cfg, robot_id)))


def client_config_dict(
    connect: tuple[str, ...],
    *,
    tls_ca: str | None = None,
    tls_cert: str | None = None,
    tls_key: str | None = None,
    timeout_ms: int = 3000,
    mode: str = "client",
) -> dict[str, Any]:
    """A tool's session (``wmr telemetry``, ``wmr cmd``): a client of the given endpoints, no scouting."""
    out: dict[str, Any] = {
        "mode": mode,
        "listen": {"endpoints": []},
        "connect": {"endpoints": list(connect), "timeout_ms": timeout_ms},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    if tls_ca:
        out["transport"] = {"link": {"tls": tls_block(tls_ca, tls_cert, tls_key, bool(tls_cert and tls_key))}}
    return out


def client_config(connect: tuple[str, ...], **kwargs: Any) -> zenoh.Config:
    import zenoh

    return zenoh.Config.from_json5(json.dumps(client_config_dict(connect, **kwargs)))


def router_access_control(
    robots: dict[str, str], operators: tuple[str, ...], viewers: tuple[str, ...]
) -> dict[str, Any]:
    """``access_control`` for a fleet's zenohd router: ``robots`` maps robot_id -> its certificate's CN.

    Each robot may only publish, answer and show liveliness on its own keys; viewers may read every
    robot; operators may read and command every robot. Default deny: anything else (another CN, a
    robot commanding a robot, a viewer's command) is dropped by the router. docs/security.md.
    """
    read = ["wmr/*/telemetry/**", "wmr/*/status", "wmr/*/alive"]
    rules: list[dict[str, Any]] = [
        {
            "id": "read-in",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": read,
        },
        {
            "id": "read-out",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["put", "delete", "reply", "declare_queryable", "liveliness_token"],
            "key_exprs": read,
        },
        {
            "id": "command-in",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["query", "put", "liveliness_token"],
            "key_exprs": ["wmr/*/cmd/**"],
        },
        {
            "id": "command-out",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["reply", "declare_queryable", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": ["wmr/*/cmd/**"],
        },
        {
            "id": "to-robots",  # what the router forwards to a robot: interest in its data, queries
            "permission": "allow",
            "flows": ["egress"],
            "messages": [
                "declare_subscriber",
                "query",
                "declare_liveliness_subscriber",
                "liveliness_query",
                "liveliness_token",
            ],
            "key_exprs": ["wmr/*/telemetry/**", "wmr/*/status", "wmr/*/alive", "wmr/*/cmd/**"],
        },
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for robot_id, cn in sorted(robots.items()):
        base = f"wmr/{robot_id}"
        rules.append(
            {
                "id": f"robot-{robot_id}",
                "permission": "allow",
                "flows": ["ingress"],
                "messages": ["put", "delete", "declare_queryable", "reply", "liveliness_token"],
                "key_exprs": [f"{base}/telemetry/**", f"{base}/status", f"{base}/alive", f"{base}/cmd/**"],
            }
        )
        rules.append(
            {  # its operators' tokens (wmr/<id>/cmd/operator/*): what its link_loss_stop watches
                "id": f"robot-{robot_id}-operators",
                "permission": "allow",
                "flows": ["ingress"],
                "messages": ["declare_liveliness_subscriber", "liveliness_query"],
                "key_exprs": [f"{base}/cmd/**"],
            }
        )
        subjects.append({"id": f"robot-{robot_id}", "cert_common_names": [cn]})
        policies.append(
            {
                "id": f"robot-{robot_id}",
                "rules": [f"robot-{robot_id}", f"robot-{robot_id}-operators", "to-robots"],
                "subjects": [f"robot-{robot_id}"],
            }
        )
    return _acl(rules, subjects, policies, operators, viewers)


def router_config_dict(
    listen: tuple[str, ...],
    *,
    tls_ca: str,
    tls_cert: str,
    tls_key: str,
    robots: dict[str, str],
    operators: tuple[str, ...],
    viewers: tuple[str, ...],
) -> dict[str, Any]:
    """A fleet router's config (what docs/security.md shows for zenohd): mTLS and the fleet ACL."""
    return {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tls": tls_block(tls_ca, tls_cert, tls_key, True)}},
        "access_control": router_access_control(robots, operators, viewers),
    }
