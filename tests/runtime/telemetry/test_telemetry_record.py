"""``wmr telemetry``: --json lines, --record to MCAP (a JSON-schema channel per robot topic), --plot."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from mcap.reader import make_reader
from test_telemetry_pubsub import tick_sample
from wmr.runtime.cli.telemetry import main as cli
from wmr.runtime.telemetry.publisher import TelemetryNode
from wmr.runtime.telemetry.schema import EVENT_SCHEMA, STATE_SCHEMA, STATUS_SCHEMA
from wmr.runtime.telemetry.subscriber import RobotView, format_line


class Feeder:
    """Publishes state at 50 Hz and an event now and then from a thread, while the CLI runs."""

    def __init__(self, nodes: list[TelemetryNode]) -> None:
        self.nodes = nodes
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="feeder", daemon=True)

    def _run(self) -> None:
        i = 0
        while not self.stop.is_set():
            for n in self.nodes:
                n.offer_state(tick_sample(n.robot_id, i, 50.0))
                if i % 25 == 0:
                    n.offer_event("heartbeat", i=i)
            i += 1
            time.sleep(0.02)


@pytest.fixture
def feeding(make_node: Callable[..., Any], router: Callable[[], str]) -> Iterator[str]:
    r = router()
    nodes = [make_node(rid, mode="client", listen=(), connect=(r,))[0] for rid in ("r1", "r2")]
    f = Feeder(nodes)
    f.thread.start()
    yield r
    f.stop.set()
    f.thread.join(timeout=2.0)


def test_json_lines_one_per_sample(feeding: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["telemetry", "--robot", "r2", "--connect", feeding, "--json", "--duration", "1.0"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    kinds = {p["schema"] for p in lines}
    assert {STATE_SCHEMA, EVENT_SCHEMA, STATUS_SCHEMA} <= kinds
    assert {p["robot"] for p in lines} == {"r2"}
    assert len([p for p in lines if p["schema"] == STATE_SCHEMA]) >= 30


def test_record_then_plot(feeding: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.mcap"
    assert cli(["telemetry", "--connect", feeding, "--record", str(out), "--duration", "1.5"]) == 0
    assert "recorded" in capsys.readouterr().err
    topics: dict[str, int] = {}
    with out.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        for schema, channel, message in reader.iter_messages():
            if not channel.topic.startswith("wmr/"):
                continue  # the Foxglove channels (/r1/pose ...): tests/runtime/foxglove
            assert schema is not None and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            payload = json.loads(message.data)
            jsonschema.Draft202012Validator(json.loads(schema.data)).validate(payload)
            assert payload["schema"] == schema.name
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
    for robot in ("r1", "r2"):
        assert topics.get(f"wmr/{robot}/telemetry/state", 0) >= 40
        assert topics.get(f"wmr/{robot}/telemetry/events", 0) >= 1
        assert topics.get(f"wmr/{robot}/status", 0) == 1
    pytest.importorskip("matplotlib", reason="--plot needs the plot extra (matplotlib)")
    png = tmp_path / "run.png"
    assert cli(["telemetry", "--plot", str(out), "--out", str(png)]) == 0
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli(["telemetry", "--plot", str(tmp_path / "missing.mcap")]) == 2  # usage: no such file


def test_live_view_lines(feeding: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Not a terminal here: one block of lines a second, one line per robot."""
    assert cli(["telemetry", "--connect", feeding, "--duration", "1.3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(line.startswith("r1 ") for line in lines) and any(line.startswith("r2 ") for line in lines)
    line = next(line for line in lines if line.startswith("r1 "))
    assert " up " in line and "pose=(" in line and "wake_p99=" in line and "rate=" in line


def test_format_line_without_data() -> None:
    assert "no state yet" in format_line(RobotView("r7"))


def test_usage_errors() -> None:
    assert cli(["telemetry", "--duration", "0"]) == 2
    assert cli(["telemetry", "--out", "x.png"]) == 2
    assert cli(["telemetry", "--plot", "a.mcap", "--record", "b.mcap"]) == 2
    assert cli(["telemetry", "--connect", "tls/127.0.0.1:1"]) == 2
