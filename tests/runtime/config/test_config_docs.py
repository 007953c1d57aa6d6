"""docs/configuration.md stays honest: it names every key of configs/sim.yaml and configs/robot.yaml and
every settings field (backends, estimator, safety), its defaults and units match the code, and the validation it describes (the
cross-checks, the CAN bus-load table) is what ``wmr check-config`` does.

How the doc is read: it is split at its ``##`` headings; the section of a top-level key is the one
headed exactly `` `key` `` (subsections ``###`` included). A key is "mentioned" in a section when it
appears in backticks, alone or as the last part of a dotted path (`` `gc_freeze` ``,
`` `realtime.gc_freeze` ``), or as a bare table cell. Each backend's settings table is the ``###``
subsection headed `` `drivers.<kind>`, backend `<backend>` ``; a backend whose one settings class
serves several kinds (``sensorboard``: ranges, obstacle, touch) is documented once, headed
`` `drivers.<kind1>`, `drivers.<kind2>`, ..., backend `<backend>` ``, and that table is checked for
each kind named.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from wmr.control.estimator import EstimatorSettings
from wmr.drivers import registry
from wmr.drivers.settings import describe_settings
from wmr.runtime.cli.main import main
from wmr.runtime.safety import SafetyConfig

ROOT = Path(__file__).resolve().parents[3]
DOC_PATH = ROOT / "docs" / "configuration.md"
SIM_PATH = ROOT / "configs" / "sim.yaml"
ROBOT_PATH = ROOT / "configs" / "robot.yaml"

TOP_LEVEL = (
    "robot_id",
    "robot",
    "loop",
    "trajectory",
    "controller",
    "estimator",
    "drivers",
    "sim",
    "safety",
    "systemd",
    "telemetry",
)

# --------------------------------------------------------------------------- reading the doc


def _sections(text: str, level: int) -> dict[str, str]:
    """Heading text -> body (up to the next heading of this level or higher), fenced code ignored."""
    out: dict[str, str] = {}
    current: str | None = None
    body: list[str] = []
    fenced = False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
        m = None if fenced else re.match(r"^(#{1,6}) (.*)$", line)
        if m is not None and len(m.group(1)) <= level:
            if current is not None:
                out[current] = "\n".join(body)
            current = m.group(2).strip() if len(m.group(1)) == level else None
            body = []
        elif current is not None:
            body.append(line)
    if current is not None:
        out[current] = "\n".join(body)
    return out


@pytest.fixture(scope="module")
def doc() -> str:
    return DOC_PATH.read_text(encoding="utf-8")


def _top_section(doc: str, key: str) -> str:
    sections = _sections(doc, 2)
    heading = f"`{key}`"
    assert heading in sections, f"docs/configuration.md has no section '## {heading}'"
    return sections[heading]


_BACKEND_HEADING = re.compile(r"((?:`drivers\.\w+`, )+)backend `([\w-]+)`")


def _backend_sections(doc: str) -> dict[tuple[str, str], str]:
    """(kind, backend) -> body of its settings subsection; a heading may name several kinds."""
    out: dict[tuple[str, str], str] = {}
    for heading, body in _sections(_top_section(doc, "drivers"), 3).items():
        m = _BACKEND_HEADING.fullmatch(heading)
        if m is None:
            continue
        for kind in re.findall(r"`drivers\.(\w+)`", m.group(1)):
            assert (kind, m.group(2)) not in out, f"drivers.{kind}, backend {m.group(2)}: documented twice"
            out[(kind, m.group(2))] = body
    return out


def _backend_section(doc: str, kind: str, backend: str) -> str:
    sections = _backend_sections(doc)
    heading = f"`drivers.{kind}`, backend `{backend}`"
    assert (kind, backend) in sections, (
        f"docs/configuration.md has no section '### {heading}' (or naming several kinds) under drivers"
    )
    return sections[(kind, backend)]


def _mentions(section: str, key: str) -> bool:
    k = re.escape(key)
    return bool(
        re.search(rf"`(?:[\w\-\[\]]+\.)*{k}`", section) or re.search(rf"^\|\s*{k}\s*\|", section, re.M)
    )


def _table_rows(section: str) -> dict[str, list[str]]:
    """First cell (a backticked key) -> the row's cells, for every table row of the section."""
    rows: dict[str, list[str]] = {}
    for line in section.splitlines():
        if not line.startswith("|"):
            continue
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
        m = re.fullmatch(r"`([\w.]+)`", cells[0]) if cells else None
        if m is not None:
            rows[m.group(1)] = cells
    return rows


# Columns of every key table: key | type | default | unit | bounds | meaning.
_DEFAULT, _UNIT = 2, 3


def _check_default(cell: str, default: object, where: str) -> None:
    """The default cell starts with the value (numbers compared to 4 significant digits)."""
    if isinstance(default, bool):
        assert cell.split()[0] == str(default).lower(), f"{where}: doc default {cell!r}, code {default!r}"
        return
    if isinstance(default, int | float):
        m = re.match(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", cell)
        assert m is not None, f"{where}: doc default {cell!r} is not a number, code {default!r}"
        assert math.isclose(float(m.group(0)), float(default), rel_tol=1e-4, abs_tol=1e-12), (
            f"{where}: doc default {cell!r}, code {default!r}"
        )
        if isinstance(default, int):
            assert "." not in m.group(0), f"{where}: an int field documented as {cell!r}"
        return
    if isinstance(default, tuple) and not default:
        assert cell == "`[]`", f"{where}: doc default {cell!r}, code ()"


# --------------------------------------------------------------------------- (1) sim.yaml keys


def _key_paths(node: Any, prefix: tuple[str, ...] = ()) -> Iterator[tuple[str, ...]]:
    if isinstance(node, dict):
        for key, value in node.items():
            path = (*prefix, str(key))
            yield path
            yield from _key_paths(value, path)


def _load(path: Path) -> Any:
    return yaml.safe_load(path.read_text(encoding="utf-8"))


SIM_KEYS = list(_key_paths(_load(SIM_PATH)))
ROBOT_KEYS = list(_key_paths(_load(ROBOT_PATH)))
FILE_KEYS = [(SIM_PATH, p) for p in SIM_KEYS] + [(ROBOT_PATH, p) for p in ROBOT_KEYS]


def test_sim_yaml_has_keys_to_check() -> None:
    assert {p[0] for p in SIM_KEYS} == set(TOP_LEVEL)
    assert ("loop", "realtime", "gc_freeze") in SIM_KEYS
    assert ("drivers", "position", "settings", "latency_s") in SIM_KEYS
    assert ("sim", "devices") in SIM_KEYS
    assert ("drivers", "drives", "settings", "bitrate") in ROBOT_KEYS


@pytest.mark.parametrize(("path", "keys"), FILE_KEYS, ids=[f"{f.name}:{'.'.join(k)}" for f, k in FILE_KEYS])
def test_every_config_file_key_is_documented(doc: str, path: Path, keys: tuple[str, ...]) -> None:
    """Every key of configs/sim.yaml and configs/robot.yaml, settings in their backend's table."""
    section = _top_section(doc, keys[0])
    if len(keys) > 1:
        assert _mentions(section, keys[-1]), (
            f"{path.name}: {'.'.join(keys)}: '{keys[-1]}' is not mentioned in the '## `{keys[0]}`' section"
        )
    if keys[0] == "drivers" and len(keys) == 4 and keys[2] == "settings":
        backend = _load(path)["drivers"][keys[1]]["backend"]
        assert _mentions(_backend_section(doc, keys[1], backend), keys[3]), (
            f"{path.name}: {'.'.join(keys)}: not in the table of backend {backend!r}"
        )


def test_every_top_level_key_has_a_section(doc: str) -> None:
    for key in TOP_LEVEL:
        _top_section(doc, key)


def test_every_driver_kind_is_documented(doc: str) -> None:
    section = _top_section(doc, "drivers")
    for kind in registry.known_kinds():
        assert _mentions(section, kind), kind


# --------------------------------------------------------------------------- (2) settings fields


BACKENDS = sorted(registry.BACKENDS)


@pytest.mark.parametrize(("kind", "backend"), BACKENDS, ids=[f"{k}-{b}" for k, b in BACKENDS])
def test_every_backend_setting_is_documented(doc: str, kind: str, backend: str) -> None:
    section = _backend_section(doc, kind, backend)
    rows = _table_rows(section)
    for info in describe_settings(registry.settings_type(kind, backend)):
        where = f"drivers.{kind}.settings.{info.name} ({backend})"
        assert info.name in rows, f"{where}: no table row"
        cells = rows[info.name]
        _check_default(cells[_DEFAULT], info.default, where)
        if info.unit:
            assert info.unit in cells[_UNIT], f"{where}: unit {cells[_UNIT]!r}, code {info.unit!r}"
    extra = set(rows) - {info.name for info in describe_settings(registry.settings_type(kind, backend))}
    assert not extra, f"drivers.{kind} ({backend}): documented keys the backend does not have: {extra}"


def test_backend_sections_name_registered_backends(doc: str) -> None:
    """No table for a backend that does not exist; kinds documented together share one settings class."""
    sections = _backend_sections(doc)
    for kind, backend in sections:
        assert (kind, backend) in registry.BACKENDS, f"drivers.{kind}, backend {backend}: not registered"
    bodies: dict[str, list[tuple[str, str]]] = {}
    for key, body in sections.items():
        bodies.setdefault(body, []).append(key)
    for keys in bodies.values():
        types = {registry.settings_type(kind, backend) for kind, backend in keys}
        assert len(types) == 1, f"{keys}: documented together but with different settings classes {types}"


def test_every_estimator_setting_is_documented(doc: str) -> None:
    rows = _table_rows(_top_section(doc, "estimator"))
    fields = [f for f in dataclasses.fields(EstimatorSettings) if f.init]
    for f in fields:
        where = f"estimator.{f.name}"
        assert f.name in rows, f"{where}: no table row"
        _check_default(rows[f.name][_DEFAULT], f.default, where)
    extra = set(rows) - {f.name for f in fields}
    assert not extra, f"estimator: documented keys EstimatorSettings does not have: {extra}"


def test_every_safety_setting_is_documented(doc: str) -> None:
    """The `safety` section is built from SafetyConfig (build_settings): one row per field, its default."""
    rows = _table_rows(_top_section(doc, "safety"))
    fields = [f for f in dataclasses.fields(SafetyConfig) if f.init]
    for f in fields:
        where = f"safety.{f.name}"
        assert f.name in rows, f"{where}: no table row"
        _check_default(rows[f.name][_DEFAULT], f.default, where)
    extra = set(rows) - {f.name for f in fields}
    assert not extra, f"safety: documented keys SafetyConfig does not have: {extra}"


# --------------------------------------------------------------------------- (3), (4) check-config


def _check(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(["check-config", str(path)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_check_config_accepts_the_embedded_default(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _check(SIM_PATH, capsys)
    assert code == 0, err
    assert "OK" in out


Mutation = Callable[[dict[str, Any]], None]


def _fal(bandwidth_radps: float, rate_hz: float) -> Mutation:
    def mutate(c: dict[str, Any]) -> None:
        c["controller"]["observer"] = {"kind": "fal", "bandwidth_radps": bandwidth_radps}
        c["loop"]["rate_hz"] = rate_hz

    return mutate


def _broken_copy(tmp_path: Path, mutate: Mutation, base: Path = SIM_PATH) -> Path:
    cfg = _load(base)
    mutate(cfg)
    path = tmp_path / "broken.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False), encoding="utf-8")
    # robot.yaml's telemetry uses TLS with certificates beside the file (tls/): stand-ins for the check.
    (tmp_path / "tls").mkdir(exist_ok=True)
    for name in ("ca.crt", "robot.crt", "robot.key"):
        (tmp_path / "tls" / name).write_text("placeholder\n")
    return path


BROKEN: list[tuple[str, Mutation, str]] = [
    ("unknown-key-in-loop", lambda c: c["loop"].update(rate=500), "loop.rate"),
    ("unknown-top-level-key", lambda c: c.update(sims={}), "sims"),
    ("rate-not-a-number", lambda c: c["loop"].update(rate_hz="fast"), "loop.rate_hz"),
    (
        "position-rate-negative",
        lambda c: c["drivers"]["position"]["settings"].update(rate_hz=-1),
        "drivers.position.settings.rate_hz",
    ),
    # (witmotion is registered now: with the fake's settings it fails at drivers.imu.settings.rate_hz.)
    ("unknown-backend", lambda c: c["drivers"]["imu"].update(backend="bno055"), "drivers.imu.backend"),
    ("no-drives", lambda c: c["drivers"].pop("drives"), "drivers.drives"),
    ("fake-without-sim", lambda c: c.pop("sim"), "sim"),
    # bandwidth * dt = 600 * 0.002 = 1.2 and 1000 * 0.001 = 1: fal needs < 1.
    ("fal-600-at-500hz", _fal(600.0, 500), "controller.observer.bandwidth_radps"),
    ("fal-1000-at-1khz", _fal(1000.0, 1000), "controller.observer.bandwidth_radps"),
    ("robot-id-with-space", lambda c: c.update(robot_id="my robot"), "robot_id"),
]


@pytest.mark.parametrize(("mutate", "key_path"), [b[1:] for b in BROKEN], ids=[b[0] for b in BROKEN])
def test_check_config_rejects_with_key_path(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], mutate: Mutation, key_path: str
) -> None:
    code, _, err = _check(_broken_copy(tmp_path, mutate), capsys)
    assert code == 2, err
    assert f"configuration error: {key_path}: " in err


def test_fal_observer_300_at_1khz_is_stable(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """300 rad/s * 3 ms (the largest clamped dt) = 0.9 < 1: accepted (the documented rule)."""
    code, _, err = _check(_broken_copy(tmp_path, _fal(300.0, 1000)), capsys)
    assert code == 0, err


def test_fal_observer_600_at_1khz_is_refused_at_the_clamped_dt(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 10.4: 600 rad/s is stable at the nominal 1 ms but not at the 3 ms the loop may clamp to."""
    code, _, err = _check(_broken_copy(tmp_path, _fal(600.0, 1000)), capsys)
    assert code == 2
    assert "controller.observer.bandwidth_radps" in err


def test_robot_id_with_trailing_newline_is_rejected(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _check(_broken_copy(tmp_path, lambda c: c.update(robot_id="sim\n")), capsys)
    assert code == 2
    assert "configuration error: robot_id: " in err


def test_check_config_accepts_the_robot_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """configs/robot.yaml (real drivers, no sim) passes, with its TLS files in place: check-config opens
    no device; without the certificates it names the missing file."""
    code, out, err = _check(_broken_copy(tmp_path, lambda c: None, base=ROBOT_PATH), capsys)
    assert code == 0, err
    assert "OK" in out
    code, _, err = _check(ROBOT_PATH, capsys)
    assert code == 2 and "telemetry.tls.ca_file: file not found" in err


def _rate_and_bitrate(rate_hz: float, bitrate: int) -> Mutation:
    def mutate(c: dict[str, Any]) -> None:
        c["loop"]["rate_hz"] = rate_hz
        c["drivers"]["drives"]["settings"]["bitrate"] = bitrate

    return mutate


def test_can_bus_load_over_80_percent_is_rejected(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """1 kHz on 500 kbit/s: 705 bits a cycle, about 141 % (143 % with heartbeats) > 80 %."""
    path = _broken_copy(tmp_path, _rate_and_bitrate(1000, 500_000), base=ROBOT_PATH)
    code, _, err = _check(path, capsys)
    assert code == 2, err
    assert "configuration error: drivers.drives.settings.bitrate: " in err


def test_can_bus_load_of_1khz_at_1mbit_is_accepted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """1 kHz on 1 Mbit/s: about 71 % <= 80 % (the documented table)."""
    code, _, err = _check(_broken_copy(tmp_path, _rate_and_bitrate(1000, 1_000_000), base=ROBOT_PATH), capsys)
    assert code == 0, err


_LOAD_ROW = re.compile(
    r"^\|\s*(\d+) Hz\s*\|\s*(\d+) (Mbit|kbit)/s\s*\|\s*([\d.]+) %\s*\|\s*([\d.]+) %\s*\|\s*(accepted|refused)",
    re.M,
)


def test_documented_bus_loads(doc: str) -> None:
    """The doc's bus-load table (rate, bitrate, cycle alone, with heartbeats every 20 ms, verdict) is
    what wmr.drivers.cia402.protocol.bus_load computes, and the verdict is the 80 % rule."""
    from wmr.drivers.cia402.protocol import bus_load

    rows = _LOAD_ROW.findall(doc)
    assert len(rows) >= 3, "the bus-load table has no rows"
    seen = set()
    for rate, rate_bits, unit, cycle, with_hb, verdict in rows:
        bitrate = int(rate_bits) * (1_000_000 if unit == "Mbit" else 1000)
        seen.add((int(rate), bitrate))
        where = f"{rate} Hz, {bitrate} bit/s"
        for doc_pct, load in (
            (cycle, bus_load(float(rate), bitrate)),
            (with_hb, bus_load(float(rate), bitrate, heartbeat_ms=20)),
        ):
            # 35.3 % or 141 %: the doc rounds to its last digit
            step = 10.0 ** -len(doc_pct.partition(".")[2])
            assert abs(float(doc_pct) - 100 * load) <= 0.5 * step + 1e-9, (
                f"{where}: doc {doc_pct} %, code {load:.2%}"
            )
        accepted = bus_load(float(rate), bitrate, heartbeat_ms=20) <= 0.8
        assert verdict == ("accepted" if accepted else "refused"), f"{where}: doc says {verdict}"
    assert {(500, 1_000_000), (1000, 1_000_000), (1000, 500_000)} <= seen
