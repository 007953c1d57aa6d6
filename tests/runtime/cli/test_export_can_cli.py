"""`wmr export-can`: each frame on the wire once, however many streams received it (docs/replay.md)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
from wmr.drivers.candump import LoggedFrame, parse_line
from wmr.runtime.cli.main import main
from wmr.runtime.record import format as rf
from wmr.runtime.record.reader import read_recording

KEPT = Path(__file__).resolve().parents[2] / "data" / "emulated-2s.mcap"


def _export(tmp_path: Path, *extra: str) -> list[LoggedFrame]:
    out = tmp_path / "can.log"
    assert main(["export-can", str(KEPT), str(out), *extra]) == 0
    frames = [parse_line(line, i) for i, line in enumerate(out.read_text(encoding="utf-8").splitlines(), 1)]
    assert all(isinstance(f, LoggedFrame) for f in frames)
    return [f for f in frames if isinstance(f, LoggedFrame)]


def _duplicates(frames: list[LoggedFrame]) -> list[tuple[float, int, str]]:
    """Frames of the same id and payload within 1 us of the previous one of that content."""
    last: dict[tuple[int, bytes], int] = {}
    dups = []
    for f in sorted(frames, key=lambda f: f.t_s):
        us = round(f.t_s * 1e6)
        key = (f.arbitration_id, bytes(f.data))
        if key in last and us - last[key] <= 1:
            dups.append((f.t_s, f.arbitration_id, bytes(f.data).hex()))
        last[key] = us
    return dups


def _bus_counts() -> tuple[Counter[int], Counter[int]]:
    """Per id: the frames the runtime sent (tx records), and the most any one stream received."""
    rec = read_recording(KEPT)
    sent: Counter[int] = Counter()
    received: Counter[int] = Counter()
    for s in rec.streams.values():
        if s.kind != "can":
            continue
        for items in s.tx.values():
            sent.update(e.id for e in items if isinstance(e, rf.CanItem) and e.kind == rf.KIND_FRAME)
        for i, n in Counter(it.id for _, it in s.rx_times).items():
            received[i] = max(received[i], n)
    return sent, received


@pytest.mark.parametrize("extra", [(), ("--tx",)])
def test_each_frame_is_written_once(tmp_path: Path, extra: tuple[str, ...]) -> None:
    frames = _export(tmp_path, *extra)
    assert frames
    assert _duplicates(frames)[:5] == []


def test_frames_per_id_are_what_the_bus_carried(tmp_path: Path) -> None:
    sent, received = _bus_counts()
    got = Counter(f.arbitration_id for f in _export(tmp_path, "--tx"))
    # What the runtime sent is on the wire once per send; every other frame once, as often as the
    # stream that heard all of it received it (both streams hear the emulated drives' TPDOs).
    expected = {i: sent[i] if i in sent else received[i] for i in set(sent) | set(received)}
    assert dict(got) == expected
    assert got[0x181] == received[0x181] > 500  # the 500 Hz TPDO1 of drive 1, once each
    assert got[0x201] == sent[0x201]  # the runtime's RPDO: its tx record and another stream's copy


def test_without_tx_the_frames_received(tmp_path: Path) -> None:
    _, received = _bus_counts()
    got = Counter(f.arbitration_id for f in _export(tmp_path))
    assert dict(got) == {i: n for i, n in received.items()}
