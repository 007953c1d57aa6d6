"""The CAN safety sensor board: the shipped DBC, the mapping layer, the three drivers sharing one link,
and the emulator over python-can's in-process ``virtual`` bus (each test on a channel of its own)."""

from __future__ import annotations

import itertools
import math
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TypeVar

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wmr.drivers.errors import DriverConfigError, DriverError, DriverOpenError
from wmr.drivers.interfaces import ObstacleDetector, RangeSensorGeometry, RangeSensors, TouchSensor
from wmr.drivers.sensorboard.dbc import BoardDecoder, load_database, parse_signal_list
from wmr.drivers.sensorboard.driver import (
    SensorBoardObstacle,
    SensorBoardRanges,
    SensorBoardSettings,
    SensorBoardTouch,
    shared_links,
)
from wmr.drivers.settings import SettingError
from wmr.drivers.sim.emulators.sensorboard import SensorBoardEmulator
from wmr.drivers.sim.world import Obstacle, SimWorld
from wmr.drivers.ultrasonic_ring import DEFAULT_RING

US1, US2, OBS, TOUCH, STATUS = 0x310, 0x311, 0x320, 0x330, 0x3F0
BOARD_IDS = (US1, US2, OBS, TOUCH, STATUS)
LENGTHS = {US1: 8, US2: 8, OBS: 3, TOUCH: 1, STATUS: 4}

Driver = SensorBoardRanges | SensorBoardObstacle | SensorBoardTouch
D = TypeVar("D", SensorBoardRanges, SensorBoardObstacle, SensorBoardTouch)


@pytest.fixture
def channel() -> str:
    return f"sensorboard-{uuid.uuid4().hex[:12]}"


@pytest.fixture
def board(channel: str) -> Iterator[can.BusABC]:
    """The board's side of the bus, to send hand-built frames."""
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    yield bus
    bus.shutdown()


def _settings(channel: str, **kw: object) -> SensorBoardSettings:
    return SensorBoardSettings(interface="virtual", channel=channel, **kw)  # type: ignore[arg-type]


def _decoder() -> BoardDecoder:
    return BoardDecoder(load_database(), SensorBoardSettings().mapping())


def _send(bus: can.BusABC, frame_id: int, data: bytes | str) -> None:
    raw = bytes.fromhex(data) if isinstance(data, str) else data
    bus.send(can.Message(arbitration_id=frame_id, is_extended_id=False, data=raw))


def _obstacle_frame(detected: bool, distance_raw: int, counter: int, status: int = 0) -> bytes:
    return bytes([int(detected) | (status << 1) | (counter << 4), distance_raw & 0xFF, distance_raw >> 8])


def _touch_frame(zones: int, counter: int) -> bytes:
    return bytes([zones | (counter << 4)])


def _status_frame(heartbeat: int, errors: int = 0) -> bytes:
    return bytes([heartbeat, errors, 1, 0])


class _Opened:
    """Drivers opened for a test and closed after it, whatever happens."""

    def __init__(self) -> None:
        self.drivers: list[Driver] = []

    def __call__(self, d: D) -> D:
        d.open()
        self.drivers.append(d)
        return d


@pytest.fixture
def opened() -> Iterator[_Opened]:
    o = _Opened()
    yield o
    for d in o.drivers:
        d.close()


def _poll_all(drivers: tuple[Driver, ...], now_s: float) -> None:
    for d in drivers:
        d.poll(now_s)


def _run(
    drivers: tuple[Driver, ...], seconds: float, until: Callable[[], bool] | None = None, dt: float = 0.002
) -> float:
    """Poll in real time (monotonic now_s) for up to `seconds`, or until `until()` holds; the last now_s."""
    t_end = time.monotonic() + seconds
    now = time.monotonic()
    while now < t_end:
        _poll_all(drivers, now)
        if until is not None and until():
            break
        time.sleep(dt)
        now = time.monotonic()
    return now


# ---------------------------------------------------------------- the DBC


def test_shipped_dbc_loads_with_the_board_messages() -> None:
    db = load_database()
    assert {m.name: (m.frame_id, m.length) for m in db.messages} == {
        "ULTRASONIC_1": (US1, 8),
        "ULTRASONIC_2": (US2, 8),
        "OBSTACLE": (OBS, 3),
        "TOUCH": (TOUCH, 1),
        "BOARD_STATUS": (STATUS, 4),
    }
    assert {n.name for n in db.nodes} == {"SENSOR_BOARD", "WMR_RUNTIME"}
    cycle = {m.name: m.cycle_time for m in db.messages}
    assert cycle == {"ULTRASONIC_1": 50, "ULTRASONIC_2": 50, "OBSTACLE": 50, "TOUCH": 20, "BOARD_STATUS": 100}
    for m in db.messages:
        assert not m.is_extended_frame and m.senders == ["SENSOR_BOARD"] and m.comment
    r = db.get_message_by_name("ULTRASONIC_1").get_signal_by_name("US_RANGE_0")
    assert (r.length, r.scale, r.offset, r.unit, r.is_signed) == (16, 0.001, 0, "m", False)
    assert r.choices is not None and str(r.choices[0xFFFF]) == "NO_ECHO"
    assert db.get_message_by_name("OBSTACLE").get_signal_by_name("OBS_COUNTER").length == 4
    assert load_database() is db  # parsed once


def test_default_mapping_matches_the_shipped_dbc() -> None:
    dec = _decoder()  # raises DriverConfigError if a default names a missing signal
    assert dec.frame_ids == BOARD_IDS
    assert dec.frame_ids_for("ranges") == (US1, US2, STATUS)
    assert dec.frame_ids_for("obstacle") == (OBS, STATUS)
    assert dec.frame_ids_for("touch") == (TOUCH, STATUS)
    assert dec.counter_modulus == {
        "OBSTACLE.OBS_COUNTER": 16,
        "TOUCH.TOUCH_COUNTER": 16,
        "BOARD_STATUS.BOARD_HEARTBEAT": 256,
    }
    assert SensorBoardSettings().sensors == DEFAULT_RING


# ---------------------------------------------------------------- golden frames


def test_golden_ultrasonic_frame() -> None:
    # 0.5 m = 500 = 0x01F4, 1.234 m = 1234 = 0x04D2, no echo = 0xFFFF, 3.0 m = 3000 = 0x0BB8; little-endian
    ups = _decoder().decode(US1, bytes([0xF4, 0x01, 0xD2, 0x04, 0xFF, 0xFF, 0xB8, 0x0B]))
    assert [(u.kind, u.slot) for u in ups] == [("range", i) for i in range(4)]
    assert [u.value for u in ups] == [pytest.approx(0.5), pytest.approx(1.234), math.inf, pytest.approx(3.0)]
    assert ups[1].signal == "ULTRASONIC_1.US_RANGE_1"
    ups2 = _decoder().decode(US2, bytes([0x01, 0x00, 0, 0, 0xFE, 0xFF, 0xFF, 0xFF]))
    assert [(u.slot, u.value) for u in ups2] == [
        (4, 0.001),
        (5, 0.0),
        (6, pytest.approx(65.534)),
        (7, math.inf),
    ]


def test_golden_obstacle_frame() -> None:
    # detected bit 0, status 0, counter 5 in bits 4-7 -> 0x51; 0.42 m = 420 = 0x01A4
    ups = {u.kind: u for u in _decoder().decode(OBS, bytes([0x51, 0xA4, 0x01]))}
    assert ups["obstacle_detected"].value == 1.0
    assert ups["obstacle_distance"].value == pytest.approx(0.42)
    assert ups["counter"].value == 5 and ups["counter"].signal == "OBSTACLE.OBS_COUNTER"
    assert ups["fault"].value == 0.0
    clear = {u.kind: u for u in _decoder().decode(OBS, bytes([0x00, 0xFF, 0xFF]))}
    assert clear["obstacle_detected"].value == 0.0 and math.isnan(clear["obstacle_distance"].value)


def test_golden_touch_frame() -> None:
    ups = _decoder().decode(TOUCH, bytes([0x01]))  # front pressed, counter 0
    touch = [(u.signal, u.value) for u in ups if u.kind == "touch"]
    assert touch == [
        ("TOUCH.TOUCH_FRONT", 1.0),
        ("TOUCH.TOUCH_REAR", 0.0),
        ("TOUCH.TOUCH_LEFT", 0.0),
        ("TOUCH.TOUCH_RIGHT", 0.0),
    ]


def test_golden_frames_through_the_drivers(channel: str, board: can.BusABC, opened: _Opened) -> None:
    s = _settings(channel)
    ranges, obstacle, touch = (
        opened(SensorBoardRanges(s)),
        opened(SensorBoardObstacle(s)),
        opened(SensorBoardTouch(s)),
    )
    _send(board, US1, "f401d204ffffb80b")
    _send(board, US2, "e8030000ffff1027")  # 1.0 m, 0 m, no echo, 10.0 m (beyond max_range_m 3 m: inf)
    _send(board, OBS, "01a401")
    _send(board, TOUCH, "01")
    _send(board, STATUS, _status_frame(7).hex())
    _poll_all((ranges, obstacle, touch), 10.0)
    got = [r.range_m if r is not None else None for r in ranges.latest()]
    assert got == [
        pytest.approx(0.5),
        pytest.approx(1.234),
        math.inf,
        pytest.approx(3.0),
        1.0,
        0.0,
        math.inf,
        math.inf,
    ]
    assert all(r is not None and r.t_s == 10.0 and r.sensor == i for i, r in enumerate(ranges.latest()))
    ob = obstacle.latest()
    assert ob is not None and ob.detected and ob.distance_m == pytest.approx(0.42) and ob.t_s == 10.0
    tt = touch.latest()
    assert tt is not None and tt.pressed and touch.zones()["TOUCH.TOUCH_FRONT"]
    assert touch.board_status() == {
        "BOARD_STATUS.BOARD_HEARTBEAT": 7.0,
        "BOARD_STATUS.BOARD_ERRORS": 0.0,
        "BOARD_STATUS.FW_MAJOR": 1.0,
        "BOARD_STATUS.FW_MINOR": 0.0,
    }
    assert (ranges.health.messages, obstacle.health.messages, touch.health.messages) == (3, 2, 2)
    assert all(
        d.health.last_rx_s == 10.0 and not d.stale(10.1) and d.stale(10.3) for d in (ranges, obstacle, touch)
    )


# ---------------------------------------------------------------- malformed frames


@settings(max_examples=300, deadline=None)
@given(
    frame_id=st.sampled_from((*BOARD_IDS, 0x000, 0x312, 0x7FF)),
    data=st.binary(min_size=0, max_size=64),
)
def test_decode_never_raises_and_flags_wrong_lengths(frame_id: int, data: bytes) -> None:
    ups = _decoder().decode(frame_id, data)
    if frame_id not in LENGTHS:
        assert ups == []
    elif len(data) != LENGTHS[frame_id]:
        assert [u.kind for u in ups] == ["malformed"] and "bytes, expected" in ups[0].signal
    else:
        assert ups and all(u.kind != "malformed" for u in ups)
        for u in ups:
            if u.kind == "range":
                assert u.value == math.inf or 0.0 <= u.value <= 65.534 + 1e-9
            elif u.kind in ("touch", "obstacle_detected"):
                assert u.value in (0.0, 1.0)


_frames = st.lists(
    st.tuples(st.sampled_from(BOARD_IDS), st.binary(min_size=0, max_size=8)), min_size=1, max_size=40
)


@settings(max_examples=60, deadline=None)
@given(frames=_frames)
def test_random_frames_on_the_board_ids_are_counted_never_raise(frames: list[tuple[int, bytes]]) -> None:
    channel = f"sensorboard-hyp-{uuid.uuid4().hex[:12]}"
    s = _settings(channel)
    drivers = (SensorBoardRanges(s), SensorBoardObstacle(s), SensorBoardTouch(s))
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        for d in drivers:
            d.open()
        for fid, data in frames:
            _send(bus, fid, data)
        _poll_all(drivers, 1.0)
        for d in drivers:
            ids = d._decoder.frame_ids_for(d.role)
            mine = [(fid, data) for fid, data in frames if fid in ids]
            bad = sum(len(data) != LENGTHS[fid] for fid, data in mine)
            assert d.health.malformed == bad
            assert d.health.messages == len(mine) - bad
    finally:
        for d in drivers:
            d.close()
        bus.shutdown()


# ---------------------------------------------------------------- rolling counters, faults


def test_counter_gap_is_counted_as_dropped(channel: str, board: can.BusABC, opened: _Opened) -> None:
    obstacle = opened(SensorBoardObstacle(_settings(channel)))
    t = 1.0
    for counter in (14, 15, 0, 1, 4, 5):  # wraps 15 -> 0 fine; 1 -> 4 loses 2 frames
        _send(board, OBS, _obstacle_frame(False, 0xFFFF, counter))
        obstacle.poll(t)
        t += 0.05
    assert obstacle.health.dropped == 2 and obstacle.health.errors == 0
    assert "OBS_COUNTER jumped 1 -> 4" in obstacle.health.last_error
    _send(board, OBS, _obstacle_frame(False, 0xFFFF, 5))  # the same counter again: stale data resent
    obstacle.poll(t)
    assert obstacle.health.errors == 1 and "repeated" in obstacle.health.last_error
    t += 1.0  # silence longer than board_timeout_s: the next counter is a fresh start
    _send(board, OBS, _obstacle_frame(False, 0xFFFF, 11))
    obstacle.poll(t)
    assert obstacle.health.dropped == 2
    assert obstacle.health.messages == 8


def test_status_heartbeat_gap_counts_for_every_driver(
    channel: str, board: can.BusABC, opened: _Opened
) -> None:
    s = _settings(channel)
    drivers = (opened(SensorBoardRanges(s)), opened(SensorBoardTouch(s)))
    for k, hb in enumerate((254, 255, 0, 3)):
        _send(board, STATUS, _status_frame(hb))
        _poll_all(drivers, 1.0 + 0.1 * k)
    assert [d.health.dropped for d in drivers] == [2, 2]


def test_fault_signals_are_reported(channel: str, board: can.BusABC, opened: _Opened) -> None:
    s = _settings(channel)
    ranges, obstacle = opened(SensorBoardRanges(s)), opened(SensorBoardObstacle(s))
    _send(board, OBS, _obstacle_frame(False, 0xFFFF, 0, status=1))
    _poll_all((ranges, obstacle), 1.0)
    assert obstacle.fault == "OBSTACLE.OBS_STATUS = WINDOW_DIRTY" and obstacle.health.errors == 1
    assert ranges.fault == "" and ranges.health.errors == 0  # OBSTACLE does not feed the ranges
    _send(board, STATUS, _status_frame(0, errors=0x08))
    _poll_all((ranges, obstacle), 1.01)
    assert ranges.fault == "BOARD_STATUS.BOARD_ERRORS = 8 (0x8)" and ranges.health.errors == 1
    assert obstacle.health.errors == 2
    _send(board, OBS, _obstacle_frame(False, 0xFFFF, 1, status=0))
    _send(board, STATUS, _status_frame(1, errors=0))
    _poll_all((ranges, obstacle), 1.02)
    assert ranges.fault == obstacle.fault == ""


# ---------------------------------------------------------------- the link


def test_two_drivers_share_one_link_and_both_get_data(channel: str, board: can.BusABC) -> None:
    s = _settings(channel)
    ranges, touch = SensorBoardRanges(s), SensorBoardTouch(s)
    key = ("virtual", channel, "configs:sensors.dbc")
    ranges.open()
    touch.open()
    try:
        assert shared_links()[key] == 2
        assert ranges._link is touch._link and ranges.link_key == key
        _send(board, US1, "f401f401f401f401")
        _send(board, TOUCH, _touch_frame(0b0100, 0).hex())
        ranges.poll(5.0)  # drains the bus for this tick
        assert ranges._link is not None and ranges._link.frames == 2
        touch.poll(5.0)  # same tick: no second drain, its frame is already queued for it
        assert ranges._link.frames == 2
        r0 = ranges.latest()[0]
        assert r0 is not None and r0.range_m == pytest.approx(0.5)
        tt = touch.latest()
        assert tt is not None and tt.pressed and touch.zones()["TOUCH.TOUCH_LEFT"]
        assert touch.health.messages == 1 and ranges.health.messages == 1
        ranges.close()
        assert shared_links()[key] == 1
        _send(board, TOUCH, _touch_frame(0, 1).hex())
        touch.poll(5.1)
        tt = touch.latest()
        assert tt is not None and not tt.pressed
    finally:
        ranges.close()
        touch.close()
    assert key not in shared_links()


def test_other_channels_get_their_own_link(channel: str, opened: _Opened) -> None:
    a = opened(SensorBoardRanges(_settings(channel)))
    b = opened(SensorBoardRanges(_settings(channel + "-b")))
    assert a.link_key != b.link_key and a._link is not b._link


def test_a_driver_polled_rarely_still_sees_every_frame(
    channel: str, board: can.BusABC, opened: _Opened
) -> None:
    s = _settings(channel)
    ranges, touch = opened(SensorBoardRanges(s)), opened(SensorBoardTouch(s))
    for k in range(5):
        _send(board, TOUCH, _touch_frame(1 if k == 2 else 0, k))
        ranges.poll(1.0 + k * 0.01)  # only the ranges driver is polled: it drains for both
    assert touch.health.messages == 0
    touch.poll(1.05)
    assert touch.health.messages == 5 and touch.health.dropped == 0
    tt = touch.latest()
    assert tt is not None and not tt.pressed and tt.t_s == pytest.approx(1.04)


def test_foreign_frames_on_the_channel_do_not_stall_the_drain(
    channel: str, board: can.BusABC, opened: _Opened
) -> None:
    """The board shares the channel with other devices (the drives): their frames are skipped, and
    the board's frames behind them are still read in the same tick."""
    touch = opened(SensorBoardTouch(_settings(channel)))
    for k in range(4):
        _send(board, 0x181 + k, bytes(8))  # e.g. drive PDOs
        _send(board, TOUCH, _touch_frame(1, k))
    touch.poll(1.0)
    assert touch.health.messages == 4 and touch.health.malformed == 0


def test_poll_reads_at_most_max_frames_per_tick_and_never_blocks(
    channel: str, board: can.BusABC, opened: _Opened
) -> None:
    touch = opened(SensorBoardTouch(_settings(channel, max_frames_per_poll=16)))
    for k in range(40):
        _send(board, TOUCH, _touch_frame(0, k % 16))
    touch.poll(1.0)
    touch.poll(1.0)  # same tick: nothing more is read
    assert touch.health.messages == 16
    touch.poll(1.001)
    touch.poll(1.002)
    touch.poll(1.003)
    assert touch.health.messages == 40 and touch.health.dropped == 0
    t = time.perf_counter()
    for k in range(200):
        touch.poll(2.0 + k * 0.001)  # an empty bus: recv(timeout=0) returns at once
    assert (
        time.perf_counter() - t
    ) / 200 < 0.01  # generous for a loaded machine; blocking would be far slower


def test_lifecycle(channel: str, board: can.BusABC) -> None:
    d = SensorBoardObstacle(_settings(channel))
    d.poll(1.0)  # before open: nothing, no error
    with pytest.raises(DriverError):
        d.activate()
    d.open()
    d.open()  # idempotent: one subscription
    assert shared_links()[("virtual", channel, "configs:sensors.dbc")] == 1
    d.activate()
    assert d.active
    d.close()
    assert not d.active and not d.opened
    d.close()


def test_open_failure_is_a_driver_open_error(channel: str) -> None:
    d = SensorBoardTouch(SensorBoardSettings(interface="no-such-interface", channel=channel))
    with pytest.raises(DriverOpenError):
        d.open()
    assert not d.opened


def test_implements_the_interfaces(channel: str) -> None:
    s = _settings(channel)
    ranges, obstacle, touch = SensorBoardRanges(s), SensorBoardObstacle(s), SensorBoardTouch(s)
    assert isinstance(ranges, RangeSensors) and isinstance(obstacle, ObstacleDetector)
    assert isinstance(touch, TouchSensor)
    assert ranges.count == 8 and ranges.latest() == (None,) * 8 and ranges.stale(0.0)
    assert ranges.geometry() == tuple(RangeSensorGeometry(*row) for row in DEFAULT_RING)
    assert obstacle.geometry() == RangeSensorGeometry(0.35, 0.0, 0.0, math.radians(30.0), 0.5)
    assert obstacle.latest() is None and touch.latest() is None
    assert {ranges.name, obstacle.name, touch.name} == {
        "sensorboard_ranges",
        "sensorboard_obstacle",
        "sensorboard_touch",
    }


# ---------------------------------------------------------------- settings and another board


def test_settings_are_checked() -> None:
    with pytest.raises(SettingError, match="range_signals"):
        SensorBoardSettings(sensors=DEFAULT_RING[:4])  # 8 signals for 4 sensors
    with pytest.raises(SettingError, match="touch_signals"):
        SensorBoardSettings(touch_signals="TOUCH.TOUCH_FRONT,,TOUCH.TOUCH_REAR")
    with pytest.raises(SettingError, match="obstacle_detected_signal"):
        SensorBoardSettings(obstacle_detected_signal="OBSTACLE")
    with pytest.raises(SettingError, match="board_timeout_s"):
        SensorBoardSettings(board_timeout_s=0.0)
    with pytest.raises(SettingError, match=r"sensors\[0\]\[3\]"):
        SensorBoardSettings(sensors=((0.0, 0.0, 0.0, 4.0, 3.0),) * 8)
    assert parse_signal_list(" A.B , C.D ") == ("A.B", "C.D")


def test_a_mapping_naming_a_missing_signal_is_refused() -> None:
    with pytest.raises(DriverConfigError, match="touch_signals: no signal 'TOUCH_TOP' in message TOUCH"):
        SensorBoardTouch(SensorBoardSettings(touch_signals="TOUCH.TOUCH_TOP"))
    with pytest.raises(DriverConfigError, match="status_message: no message 'STATUS'"):
        SensorBoardRanges(SensorBoardSettings(status_message="STATUS"))
    with pytest.raises(DriverConfigError, match="counter_signals"):
        SensorBoardRanges(SensorBoardSettings(counter_signals="ULTRASONIC_1.US_RANGE_0"))  # scaled
    with pytest.raises(DriverConfigError, match="cannot read"):
        SensorBoardRanges(SensorBoardSettings(dbc_path="/nonexistent/board.dbc"))


OTHER_BOARD = """VERSION ""
NS_ :
BS_:
BU_: BUMPERBOX WMR_RUNTIME
BO_ 2147488001 SONAR: 4 BUMPERBOX
 SG_ FRONT_CM : 0|12@1+ (0.01,0) [0|40.95] "m" WMR_RUNTIME
 SG_ REAR_CM : 12|12@1+ (0.01,0) [0|40.95] "m" WMR_RUNTIME
 SG_ SEQ : 24|8@1+ (1,0) [0|255] "" WMR_RUNTIME
BO_ 2147488002 BUMPER: 1 BUMPERBOX
 SG_ HIT : 0|1@1+ (1,0) [0|1] "" WMR_RUNTIME
 SG_ NEAR : 1|1@1+ (1,0) [0|1] "" WMR_RUNTIME
BA_DEF_ BO_ "GenMsgCycleTime" INT 0 10000;
BA_DEF_DEF_ "GenMsgCycleTime" 0;
BA_ "GenMsgCycleTime" BO_ 2147488001 50;
"""


def test_another_board_is_a_new_dbc_and_mapping_not_code(
    tmp_path: Path, channel: str, opened: _Opened
) -> None:
    path = tmp_path / "bumperbox.dbc"
    path.write_text(OTHER_BOARD)
    s = SensorBoardSettings(
        interface="virtual",
        channel=channel,
        dbc_path=str(path),
        range_signals="SONAR.FRONT_CM,SONAR.REAR_CM",
        no_echo_value_m=40.95,
        sensors=((0.3, 0.0, 0.0, 0.5, 4.0), (-0.3, 0.0, math.pi, 0.5, 4.0)),
        obstacle_detected_signal="BUMPER.NEAR",
        obstacle_distance_signal="",
        touch_signals="BUMPER.HIT",
        counter_signals="SONAR.SEQ",
        fault_signals="",
        status_message="",
    )
    ranges, obstacle, touch = (
        opened(SensorBoardRanges(s)),
        opened(SensorBoardObstacle(s)),
        opened(SensorBoardTouch(s)),
    )
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        ext = 0x1101  # 2147488001 is 0x80000000 | 0x1101: an extended id in DBC notation
        bus.send(can.Message(arbitration_id=ext, is_extended_id=True, data=bytes([0x7D, 0xF0, 0xFF, 0x00])))
        bus.send(
            can.Message(arbitration_id=ext, is_extended_id=False, data=bytes(4))
        )  # standard id: not ours
        bus.send(can.Message(arbitration_id=ext + 1, is_extended_id=True, data=bytes([0b11])))
        _poll_all((ranges, obstacle, touch), 2.0)
        # FRONT_CM raw 0x07D = 125 -> 1.25 m; REAR_CM raw 0xFFF -> no echo
        assert [r.range_m if r else None for r in ranges.latest()] == [pytest.approx(1.25), math.inf]
        ob, tt = obstacle.latest(), touch.latest()
        assert ob is not None and ob.detected and math.isnan(ob.distance_m)
        assert tt is not None and tt.pressed
        assert ranges.health.messages == 1 and ranges.health.malformed == 0
    finally:
        bus.shutdown()


# ---------------------------------------------------------------- with the emulator


@pytest.fixture
def ahead_world() -> SimWorld:
    """The robot at the origin facing +x, one obstacle 0.25 m in front of its front sensor."""
    return SimWorld(obstacles=[Obstacle(0.9, 0.0, 0.3)])


def _board_drivers(
    opened: _Opened, s: SensorBoardSettings
) -> tuple[SensorBoardRanges, SensorBoardObstacle, SensorBoardTouch]:
    r, o, t = opened(SensorBoardRanges(s)), opened(SensorBoardObstacle(s)), opened(SensorBoardTouch(s))
    return r, o, t


def test_obstacle_ahead_is_seen_by_the_front_not_the_rear(
    channel: str, ahead_world: SimWorld, opened: _Opened
) -> None:
    world = ahead_world
    ranges, obstacle, touch = _board_drivers(opened, _settings(channel))
    with SensorBoardEmulator(world, channel=channel, noise_m=0.005, seed=3):
        _run(
            (ranges, obstacle, touch),
            2.0,
            until=lambda: all(r is not None for r in ranges.latest()) and obstacle.latest() is not None,
        )
    expected = []
    for g in ranges.geometry():
        x, y, heading = world.body_to_map(g.x_m, g.y_m, g.yaw_rad)
        expected.append(world.cone_range(x, y, heading, g.fov_rad, g.max_range_m))
    assert expected[0] == pytest.approx(0.25) and math.isinf(expected[4])
    got = [r.range_m for r in ranges.latest() if r is not None]
    assert len(got) == 8
    for e, v in zip(expected, got, strict=True):
        if math.isinf(e):
            assert math.isinf(v)
        else:
            assert v == pytest.approx(e, abs=0.03)  # noise 5 mm std, 1 mm quantisation
    ob = obstacle.latest()
    assert ob is not None and ob.detected and ob.distance_m == pytest.approx(0.25, abs=0.002)
    assert all(math.isinf(v) for v in got[3:6])  # the rear three see nothing
    assert ranges.health.malformed == obstacle.health.malformed == 0


def test_nothing_ahead_nothing_detected(channel: str, opened: _Opened) -> None:
    ranges, obstacle, _ = _board_drivers(opened, _settings(channel))
    with SensorBoardEmulator(SimWorld(obstacles=[Obstacle(-1.0, 0.0, 0.2)]), channel=channel):
        _run(
            (ranges, obstacle),
            2.0,
            until=lambda: obstacle.latest() is not None and ranges.latest()[4] is not None,
        )
    ob = obstacle.latest()
    assert ob is not None and not ob.detected and math.isnan(ob.distance_m)
    r0, r4 = ranges.latest()[0], ranges.latest()[4]
    assert r0 is not None and math.isinf(r0.range_m)
    assert r4 is not None and r4.range_m == pytest.approx(1.0 - 0.2 - 0.35, abs=0.03)


def test_touch_press_is_seen_within_two_frames(channel: str, opened: _Opened) -> None:
    world = SimWorld()
    touch = opened(SensorBoardTouch(_settings(channel)))
    counter = "TOUCH.TOUCH_COUNTER"
    with SensorBoardEmulator(world, channel=channel):
        _run((touch,), 2.0, until=lambda: touch.latest() is not None, dt=0.001)
        tt = touch.latest()
        assert tt is not None and not tt.pressed
        with world.lock:
            world.touch_override = True
        before = touch._counters[counter][0]  # the last touch frame made before the press
        _run((touch,), 2.0, until=lambda: (t := touch.latest()) is not None and t.pressed, dt=0.001)
        frames = (touch._counters[counter][0] - before) % 16  # touch frames until it showed
        tt = touch.latest()
        assert tt is not None and tt.pressed and touch.zones()["TOUCH.TOUCH_FRONT"]
        assert 1 <= frames <= 2
        with world.lock:
            world.touch_override = None
        _run((touch,), 2.0, until=lambda: (t := touch.latest()) is not None and not t.pressed)
        tt = touch.latest()
        assert tt is not None and not tt.pressed
    assert touch.health.dropped == 0


def test_contact_presses_the_zone_it_is_in(channel: str, opened: _Opened) -> None:
    world = SimWorld(obstacles=[Obstacle(0.0, 0.5, 0.2)])  # overlapping the footprint on the left
    touch = opened(SensorBoardTouch(_settings(channel)))
    with SensorBoardEmulator(world, channel=channel):
        _run((touch,), 2.0, until=lambda: (t := touch.latest()) is not None and t.pressed)
    assert touch.zones() == {
        "TOUCH.TOUCH_FRONT": False,
        "TOUCH.TOUCH_REAR": False,
        "TOUCH.TOUCH_LEFT": True,
        "TOUCH.TOUCH_RIGHT": False,
    }


def test_board_silence_makes_every_driver_stale(channel: str, ahead_world: SimWorld, opened: _Opened) -> None:
    drivers = _board_drivers(opened, _settings(channel))
    with SensorBoardEmulator(ahead_world, channel=channel) as emu:
        now = _run(drivers, 2.0, until=lambda: not any(d.stale(time.monotonic()) for d in drivers))
        assert not any(d.stale(now) for d in drivers)
        emu.inject_silence(0.6)
        t_silent = time.monotonic()
        now = _run(drivers, 0.5)
        assert all(d.stale(now) for d in drivers)
        assert all(d.health.timeouts == 1 for d in drivers)
        assert all(d.health.last_rx_s < t_silent + 0.06 for d in drivers)  # nothing since the silence
        assert all(now - d.health.last_rx_s > d.settings.board_timeout_s for d in drivers)
        now = _run(drivers, 2.0, until=lambda: not any(d.stale(time.monotonic()) for d in drivers))
        assert not any(d.stale(now) for d in drivers)
    assert all(d.health.dropped == 0 for d in drivers)  # the board's counters stopped with it
    assert all(d.health.timeouts == 1 for d in drivers)


def test_dropped_frames_show_as_counter_gaps(channel: str, ahead_world: SimWorld, opened: _Opened) -> None:
    _, obstacle, touch = _board_drivers(opened, _settings(channel))
    with SensorBoardEmulator(ahead_world, channel=channel, seed=1) as emu:
        _run(
            (obstacle, touch), 2.0, until=lambda: touch.latest() is not None and obstacle.latest() is not None
        )
        emu.drop_probability = 0.3
        _run((obstacle, touch), 0.6)
        emu.drop_probability = 0.0
        _run((obstacle, touch), 0.1)
        lost = emu.frames_dropped
    assert lost > 0
    assert touch.health.dropped > 0 and obstacle.health.dropped > 0
    assert touch.health.dropped + obstacle.health.dropped <= lost * 2  # status gaps count for both


def test_garbage_frames_are_counted_where_they_land(
    channel: str, ahead_world: SimWorld, opened: _Opened
) -> None:
    ranges, obstacle, touch = _board_drivers(opened, _settings(channel))
    with SensorBoardEmulator(ahead_world, channel=channel) as emu:
        _run((ranges, obstacle, touch), 0.2)
        emu.inject_garbage(5, message="OBSTACLE")
        _run((ranges, obstacle, touch), 1.0, until=lambda: obstacle.health.malformed >= 5)
        emu.inject_garbage(3, message="BOARD_STATUS")
        _run((ranges, obstacle, touch), 1.0, until=lambda: ranges.health.malformed >= 3)
        _run((ranges, obstacle, touch), 0.05)
    assert obstacle.health.malformed == 8 and ranges.health.malformed == 3 and touch.health.malformed == 3


def test_stuck_sensor(channel: str, ahead_world: SimWorld, opened: _Opened) -> None:
    ranges = opened(SensorBoardRanges(_settings(channel)))
    emu = SensorBoardEmulator(ahead_world, channel=channel)
    emu.stuck_sensor(4, 1.5)
    emu.stuck_sensor(0, math.inf)
    with emu:
        _run((ranges,), 2.0, until=lambda: all(r is not None for r in ranges.latest()))
    r0, r4 = ranges.latest()[0], ranges.latest()[4]
    assert r0 is not None and math.isinf(r0.range_m)
    assert r4 is not None and r4.range_m == pytest.approx(1.5, abs=0.001)


def test_emulated_board_fault_reaches_the_drivers(
    channel: str, ahead_world: SimWorld, opened: _Opened
) -> None:
    ranges, obstacle, _ = _board_drivers(opened, _settings(channel))
    with SensorBoardEmulator(ahead_world, channel=channel) as emu:
        emu.set_signal("BOARD_STATUS.BOARD_ERRORS", 0x08)
        emu.set_signal("OBSTACLE.OBS_STATUS", 2)
        _run((ranges, obstacle), 2.0, until=lambda: bool(ranges.fault) and "SENSOR_FAULT" in obstacle.fault)
    assert ranges.fault == "BOARD_STATUS.BOARD_ERRORS = 8 (0x8)"
    assert "OBSTACLE.OBS_STATUS = SENSOR_FAULT" in obstacle.fault and "BOARD_ERRORS" in obstacle.fault
    assert ranges.health.errors == 1 and obstacle.health.errors == 2


def test_emulator_rates(channel: str, ahead_world: SimWorld, board: can.BusABC) -> None:
    counts: dict[int, int] = dict.fromkeys(BOARD_IDS, 0)
    with SensorBoardEmulator(ahead_world, channel=channel):
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            msg = board.recv(timeout=0.05)
            if msg is not None:
                counts[msg.arbitration_id] += 1
    for fid, hz in ((US1, 20), (US2, 20), (OBS, 20), (TOUCH, 50), (STATUS, 10)):
        assert hz * 0.7 <= counts[fid] <= hz * 1.3 + 1, (hex(fid), counts[fid])


def test_emulator_heartbeat_counts_up(channel: str, ahead_world: SimWorld, board: can.BusABC) -> None:
    beats: list[int] = []
    with SensorBoardEmulator(ahead_world, channel=channel, status_hz=50.0):
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end and len(beats) < 5:
            msg = board.recv(timeout=0.05)
            if msg is not None and msg.arbitration_id == STATUS:
                beats.append(msg.data[0])
                assert list(msg.data[2:]) == [1, 0]  # firmware 1.0 from the DBC start values
    assert len(beats) == 5 and all(b == a + 1 for a, b in itertools.pairwise(beats))
