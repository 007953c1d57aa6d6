"""docs/scenarios.md stays honest: its "Shipped scenarios" table has one row for every file in
configs/scenarios/ (and none for a file that is not there), and its "Scripted events" section names
every event kind and every key that runtime/sim/events.py accepts, with the default the parser gives.

The keys are the parser's own: each probe below is a minimal event of one kind (and one command), fed
to ``parse_events`` with an extra key; the refusal lists every key the parser read ("allowed here").
A kind or command without a probe fails the test (add one). The key table's rows are
``| kind | key | default | unit | meaning |``; ``required`` in the default cell means a probe without
that key is refused.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from wmr.runtime.config.tools import ConfigError
from wmr.runtime.sim.events import EVENT_KINDS, SCENARIO_COMMANDS, Event, parse_events
from wmr.runtime.sim.scenario import list_scenarios

ROOT = Path(__file__).resolve().parents[3]
DOC = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")

#: (the row's kind cell, the minimal event): one per kind, one per command that reads keys of its own.
PROBES: list[tuple[str, dict[str, Any]]] = [
    ("`obstacle`", {"kind": "obstacle", "ahead_m": 1.0}),
    ("`obstacle`", {"kind": "obstacle", "x_m": 1.0, "y_m": 2.0}),
    ("`touch`", {"kind": "touch"}),
    ("`silence`", {"kind": "silence", "device": "imu", "duration_s": 1.0}),
    ("`garbage`", {"kind": "garbage", "device": "position"}),
    ("`emcy`", {"kind": "emcy"}),
    ("`heartbeat_loss`", {"kind": "heartbeat_loss"}),
    ("`heartbeat_loss`", {"kind": "heartbeat_loss", "duration_s": 1.0}),
    ("`stall`", {"kind": "stall"}),
    *(("`command`", {"kind": "command", "command": c}) for c in ("start", "stop", "estop", "reset")),
    ("`command`", {"kind": "command", "command": "gains", "payload": "k1=2"}),
    ("`command`", {"kind": "command", "command": "trajectory", "payload": "circle radius_m=2"}),
    ("`command` (`path`)", {"kind": "command", "command": "path"}),
    ("`command` (`path`)", {"kind": "command", "command": "path", "speeds": [0.3, 0.5]}),  # read if given
    ("`command` (`velocity`)", {"kind": "command", "command": "velocity", "v_mps": 0.3}),
]

#: Where a key's default lands in the parsed Event, when it is not the attribute of the same name.
DEFAULT_OF: dict[str, Callable[[Event], object]] = {
    "wheel": lambda ev: ev.device,
    "w_radps": lambda ev: float(ev.payload.split()[1]),
    "rate_hz": lambda ev: float(ev.payload.split()[2]),
    "path_id": lambda ev: json.loads(ev.payload)["path_id"],
}


def _section(heading: str) -> str:
    start = DOC.index(f"\n## {heading}")
    end = DOC.find("\n## ", start + 1)
    return DOC[start : end if end > 0 else len(DOC)]


def _rows(text: str) -> list[list[str]]:
    rows = []
    for line in text.splitlines():
        if line.startswith("|") and not line.startswith("| ---"):
            rows.append([c.strip() for c in line.strip().strip("|").split(" | ")])
    return rows


def _keys_read(item: dict[str, Any]) -> set[str]:
    with pytest.raises(ConfigError, match="allowed here") as info:
        parse_events([{**item, "at_s": 1.0, "zz_probe": 1}])
    allowed = str(info.value).split("allowed here: ", 1)[1]
    return {k.strip() for k in allowed.split(",")}


def test_every_shipped_scenario_has_its_row() -> None:
    rows = _rows(_section("Shipped scenarios"))
    documented = [r[0].strip("`") for r in rows[1:]]
    shipped = list(list_scenarios())
    assert shipped and sorted(shipped) == sorted(f.stem for f in (ROOT / "configs/scenarios").glob("*.yaml"))
    missing = sorted(set(shipped) - set(documented))
    stale = sorted(set(documented) - set(shipped))
    assert not missing, f"docs/scenarios.md, Shipped scenarios: no row for {missing}"
    assert not stale, f"docs/scenarios.md, Shipped scenarios: rows for scenarios that do not exist: {stale}"
    assert len(documented) == len(set(documented)), "a scenario with two rows"
    for row in rows[1:]:
        assert len(row) == 2 and row[1], row


def test_every_event_kind_and_command_is_probed_and_documented() -> None:
    probed_kinds = {item["kind"] for _, item in PROBES}
    probed_commands = {item["command"] for _, item in PROBES if item["kind"] == "command"}
    assert probed_kinds == set(EVENT_KINDS), "a kind without a probe: add one to PROBES"
    assert probed_commands == set(SCENARIO_COMMANDS), "a command without a probe: add one to PROBES"
    events = _section("Scripted events")
    for kind in EVENT_KINDS:
        assert f"| `{kind}` |" in events, f"kind {kind} not in docs/scenarios.md, Scripted events"
    for command in SCENARIO_COMMANDS:
        assert f"`{command}`" in events, f"command {command} not in docs/scenarios.md, Scripted events"


def _default(cell: str, key: str) -> object:
    text = cell.strip("`")
    if text in ("true", "false"):
        return text == "true"
    if text == "forever":
        return math.inf
    if re.fullmatch(r"0x[0-9A-Fa-f]+|-?\d+", text):
        return int(text, 0)
    if re.fullmatch(r"-?\d+\.\d*", text):
        return float(text)
    return text.replace("<i>", "0")  # path_id: event<i>, the probe is event 0


def test_every_key_the_parser_reads_has_its_row_with_its_default() -> None:
    rows = _rows(_section("Scripted events"))
    table = [r for r in rows if len(r) == 5 and r[0] != "kind"]
    assert table, "the key table (| kind | key | default | unit | meaning |) is missing"
    unchecked: list[str] = []
    for kind_cell, item in PROBES:
        for key in sorted(_keys_read(item)):
            kinds = (kind_cell, kind_cell.split(" (")[0], "every kind")
            found = [r for r in table if r[0] in kinds and f"`{key}`" in re.split(r",\s*", r[1])]
            assert found, f"docs/scenarios.md, Scripted events: no row for {kind_cell} key `{key}`"
            default = found[0][2]
            without = {k: v for k, v in item.items() if k != key}
            if default.startswith("required"):  # "required", "required (or ...)", "required for ..."
                if "for" in default and key not in item:
                    unchecked.append(f"{kind_cell} {item.get('command')} {key} ({default})")
                    continue
                assert key in ("kind", "at_s") or key in item, f"{kind_cell} `{key}`: not required"
                if key not in ("kind", "ahead_m", "x_m", "y_m", "command"):  # refused in their own words
                    with pytest.raises(ConfigError, match=re.escape(key)):
                        parse_events([without if key == "at_s" else {**without, "at_s": 1.0}])
                continue
            (ev,) = parse_events([{**without, "at_s": 1.0}])  # not required: its default
            getter = DEFAULT_OF.get(key)
            if getter is None and hasattr(ev, key):
                getter = lambda e, k=key: getattr(e, k)  # noqa: E731
            if getter is None or default == "none":
                unchecked.append(f"{kind_cell} {key} ({default})")
                continue
            want = _default(default, key)
            got = getter(ev)
            assert got == want, f"{kind_cell} `{key}`: the doc says {default}, the parser gives {got!r}"
    # What a probe cannot read back (the points, the speed caps: absent by default): named, kept short.
    assert sorted(set(unchecked)) == ["`command` (`path`) points (none)", "`command` (`path`) speeds (none)"]
