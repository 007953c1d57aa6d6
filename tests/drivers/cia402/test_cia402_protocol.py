"""CiA 301/402 wire protocol: golden bytes, state machine, scaling, bus load, decoders that never raise."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from wmr.drivers.cia402 import protocol as p
from wmr.drivers.cia402.protocol import Frame
from wmr.drivers.cia402.protocol import PowerState as PS
from wmr.drivers.sim.emulators.cia402_drive import statusword_for, transition

NODES = frozenset({1, 2})


def h(text: str) -> bytes:
    return bytes.fromhex(text)


# ---------------------------------------------------------------- golden frames


def test_nmt_sync_and_heartbeat_frames() -> None:
    assert p.nmt(p.NMT_START, 2) == Frame(0x000, h("01 02"))
    assert p.nmt(p.NMT_RESET_COMMUNICATION, 1) == Frame(0x000, h("82 01"))
    assert p.nmt(p.NMT_PRE_OPERATIONAL, 0) == Frame(0x000, h("80 00"))
    assert p.sync() == Frame(0x080, b"")
    assert p.heartbeat(0x7F, p.HB_OPERATIONAL) == Frame(0x77F, h("05"))
    with pytest.raises(ValueError):
        p.nmt(0x03, 1)
    with pytest.raises(ValueError):
        p.nmt(p.NMT_START, 128)


@pytest.mark.parametrize(
    ("data", "state"),
    [("00", p.HB_BOOTUP), ("04", p.HB_STOPPED), ("05", p.HB_OPERATIONAL), ("7F", p.HB_PRE_OPERATIONAL)],
)
def test_heartbeat_decodes(data: str, state: int) -> None:
    assert p.decode(0x701, h(data), NODES) == p.Heartbeat(1, state)


def test_bad_heartbeats_are_malformed() -> None:
    assert isinstance(p.decode(0x702, h("05 00"), NODES), p.Malformed)
    assert isinstance(p.decode(0x702, b"", NODES), p.Malformed)
    assert isinstance(p.decode(0x702, h("33"), NODES), p.Malformed)


def test_sdo_download_golden() -> None:
    assert p.sdo_download(1, 0x6060, 0, 10, 1) == Frame(0x601, h("2F 60 60 00 0A 00 00 00"))
    assert p.sdo_download(1, 0x1017, 0, 20, 2) == Frame(0x601, h("2B 17 10 00 14 00 00 00"))
    assert p.sdo_download(2, 0x1016, 1, 0x7F << 16 | 100, 4) == Frame(0x602, h("23 16 10 01 64 00 7F 00"))
    assert p.sdo_download(1, 0x6071, 0, -123, 2) == Frame(0x601, h("2B 71 60 00 85 FF 00 00"))
    assert p.sdo_download(1, 0x2000, 3, 0x123456, 3) == Frame(0x601, h("27 00 20 03 56 34 12 00"))
    with pytest.raises(ValueError):
        p.sdo_download(1, 0x6060, 0, 10, 5)


def test_sdo_upload_golden_and_replies() -> None:
    assert p.sdo_upload(1, 0x6076, 0) == Frame(0x601, h("40 76 60 00 00 00 00 00"))
    up = p.decode(0x581, h("43 76 60 00 10 27 00 00"), NODES)
    assert up == p.Sdo(1, "uploaded", 0x6076, 0, h("10 27 00 00"))
    assert p.decode(0x581, h("4F 61 60 00 0A 00 00 00"), NODES) == p.Sdo(1, "uploaded", 0x6061, 0, h("0A"))
    assert p.decode(0x581, h("4B 41 60 00 37 02 00 00"), NODES) == p.Sdo(1, "uploaded", 0x6041, 0, h("37 02"))
    assert p.decode(0x582, h("47 00 20 01 01 02 03 00"), NODES) == p.Sdo(
        2, "uploaded", 0x2000, 1, h("01 02 03")
    )
    assert p.decode(0x582, h("42 00 20 01 01 02 03 04"), NODES).data == h("01 02 03 04")  # type: ignore[union-attr]
    assert p.decode(0x581, h("60 60 60 00 00 00 00 00"), NODES) == p.Sdo(1, "downloaded", 0x6060, 0)
    abort = p.decode(0x581, h("80 60 60 00 30 00 09 06"), NODES)
    assert abort == p.Sdo(1, "abort", 0x6060, 0, abort_code=0x06090030)
    assert p.abort_text(0x06090030) == "value range of parameter exceeded"
    assert p.abort_text(0x06020000) == "object does not exist in the object dictionary"
    assert p.abort_text(0x12345678) == "unknown abort code"
    assert isinstance(p.decode(0x581, h("41 00 20 00 10 00 00 00"), NODES), p.Malformed)  # segmented
    assert isinstance(p.decode(0x581, h("43 76 60 00"), NODES), p.Malformed)


def test_sdo_server_frames() -> None:
    assert p.sdo_download_ok(1, 0x6060, 0) == Frame(0x581, h("60 60 60 00 00 00 00 00"))
    assert p.sdo_upload_reply(2, 0x6061, 0, h("0A")) == Frame(0x582, h("4F 61 60 00 0A 00 00 00"))
    assert p.sdo_abort(1, 0x2000, 0, 0x06020000) == Frame(0x581, h("80 00 20 00 00 00 02 06"))
    req = p.decode_request(0x601, h("2F 60 60 00 0A 00 00 00"), NODES, 0x7F)
    assert req == p.Sdo(1, "download", 0x6060, 0, h("0A"))
    assert p.decode_request(0x601, h("40 76 60 00 00 00 00 00"), NODES, 0x7F) == p.Sdo(1, "upload", 0x6076, 0)


def test_pdo_golden() -> None:
    assert p.rpdo1(1, p.CW_ENABLE_OPERATION, 123) == Frame(0x201, h("0F 00 7B 00"))
    assert p.rpdo1(2, p.CW_SWITCH_ON, -123) == Frame(0x202, h("07 00 85 FF"))
    ev = p.decode(0x181, h("37 02 00 10 00 00 7B 00"), NODES)
    assert ev == p.Tpdo1(1, 0x0237, 4096, 123)
    assert p.power_state(0x0237) == PS.OPERATION_ENABLED
    assert p.decode(0x182, h("08 02 FF FF FF FF 85 FF"), NODES) == p.Tpdo1(2, 0x0208, -1, -123)
    assert p.decode(0x281, h("00 40 00 00"), NODES) == p.Tpdo2(1, 16384)
    assert p.decode(0x282, h("00 C0 FF FF"), NODES) == p.Tpdo2(2, -16384)
    assert p.tpdo1(1, 0x0237, 4096, 123) == Frame(0x181, h("37 02 00 10 00 00 7B 00"))
    assert p.tpdo2(2, -16384) == Frame(0x282, h("00 C0 FF FF"))
    assert isinstance(p.decode(0x181, h("37 02 00"), NODES), p.Malformed)
    assert isinstance(p.decode(0x281, h("00 40 00 00 00"), NODES), p.Malformed)


def test_emcy_decode_and_text() -> None:
    ev = p.decode(0x081, h("10 23 03 00 00 00 00 00"), NODES)
    assert ev == p.Emcy(1, 0x2310, 0x03, bytes(5))
    assert isinstance(ev, p.Emcy)
    assert "0x2310" in ev.text and "overcurrent" in ev.text and "0x03" in ev.text
    assert p.emcy(2, 0x8130, 0x11) == Frame(0x082, h("30 81 11 00 00 00 00 00"))
    assert p.emcy_text(0x3210) == "DC link overvoltage"
    assert p.emcy_text(0x4310) == "excess temperature drive"
    assert "data storage" in p.emcy_text(0x5530)
    assert "heartbeat" in p.emcy_text(0x8130)
    assert p.emcy_text(0x8611) == "following error"
    assert p.emcy_text(0x2399) == "current, device output side error"  # class fallback
    assert p.emcy_text(0x4401) == "temperature error"  # high nibble fallback
    assert p.emcy_text(0x0A00) == "unknown error class"
    assert isinstance(p.decode(0x081, h("10 23 03"), NODES), p.Malformed)


def test_foreign_frames() -> None:
    assert p.decode(0x185, h("00 00 00 00 00 00 00 00"), NODES) == p.Foreign(0x185)
    assert p.decode(0x000, h("01 00"), NODES) == p.Foreign(0x000)
    assert p.decode(0x080, b"", NODES) == p.Foreign(0x080)  # SYNC is not a drive's
    assert p.decode(0x381, h("0A"), NODES) == p.Foreign(0x381)  # TPDO3: not mapped by us
    assert p.decode(0x1_0181, bytes(8), NODES) == p.Foreign(0x1_0181)


def test_device_side_requests() -> None:
    assert p.decode_request(0x000, h("82 01"), NODES, 0x7F) == p.NmtCommand(0x82, 1)
    assert p.decode_request(0x080, b"", NODES, 0x7F) == p.SyncFrame(-1)
    assert p.decode_request(0x080, h("07"), NODES, 0x7F) == p.SyncFrame(7)
    assert p.decode_request(0x201, h("0F 00 7B 00"), NODES, 0x7F) == p.Rpdo(1, 1, h("0F 00 7B 00"))
    assert p.decode_request(0x77F, h("05"), NODES, 0x7F) == p.Heartbeat(0x7F, 5)
    assert isinstance(p.decode_request(0x000, h("01"), NODES, 0x7F), p.Malformed)


def test_error_frames() -> None:
    off = p.decode_error_frame(p.ERR_BUS_OFF, bytes(8))
    assert off.bus_off and "bus-off" in off.text
    warn = p.decode_error_frame(p.ERR_CONTROLLER, h("00 08 00 00 00 00 00 00"))
    assert warn.warning and not warn.passive and not warn.bus_off and "TX warning" in warn.text
    passive = p.decode_error_frame(p.ERR_CONTROLLER, h("00 10 00 00 00 00 00 00"))
    assert passive.passive and "RX error passive" in passive.text
    assert p.decode_error_frame(p.ERR_RESTARTED, b"").restarted


# ---------------------------------------------------------------- mapping


def test_tpdo1_mapping_writes() -> None:
    w = p.pdo_mapping_writes("tpdo", 1, 1, p.TPDO1_MAP)
    assert w == [
        p.SdoWrite(0x1800, 1, 0x8000_0181, 4),
        p.SdoWrite(0x1800, 2, 1, 1),
        p.SdoWrite(0x1A00, 0, 0, 1),
        p.SdoWrite(0x1A00, 1, 0x6041_0010, 4),
        p.SdoWrite(0x1A00, 2, 0x6064_0020, 4),
        p.SdoWrite(0x1A00, 3, 0x6077_0010, 4),
        p.SdoWrite(0x1A00, 0, 3, 1),
        p.SdoWrite(0x1800, 1, 0x181, 4),
    ]
    first = w[0]
    assert p.sdo_download(1, first.idx, first.sub, first.value, first.size) == Frame(
        0x601, h("23 00 18 01 81 01 00 80")
    )


def test_rpdo1_and_tpdo2_mapping() -> None:
    r = p.pdo_mapping_writes("rpdo", 1, 2, p.RPDO1_MAP)
    assert r[0] == p.SdoWrite(0x1400, 1, 0x8000_0202, 4) and r[-1] == p.SdoWrite(0x1400, 1, 0x202, 4)
    assert [x.value for x in r if x.idx == 0x1600 and x.sub > 0] == [0x6040_0010, 0x6071_0010]
    t2 = p.pdo_mapping_writes("tpdo", 2, 1, p.TPDO2_MAP)
    assert t2[-1] == p.SdoWrite(0x1801, 1, 0x281, 4) and p.SdoWrite(0x1A01, 1, 0x606C_0020, 4) in t2
    with pytest.raises(ValueError):
        p.pdo_mapping_writes("tpdo", 1, 1, [(0x6064, 0, 32)] * 3)


def test_configuration_writes() -> None:
    w = p.configuration_writes(1, 0x7F, 20, 100)
    assert w[0] == p.SdoWrite(0x1017, 0, 20, 2)
    assert w[-2:] == [p.SdoWrite(0x6060, 0, 10, 1), p.SdoWrite(0x1016, 1, 0x007F_0064, 4)]
    optional = [x for x in w if x.optional]
    assert {x.idx for x in optional} == {0x1401, 0x1402, 0x1403, 0x1802, 0x1803}
    assert all(x.value & p.PDO_INVALID for x in optional)


# ---------------------------------------------------------------- power state machine

CANONICAL = [
    (0x0000, PS.NOT_READY),
    (0x0040, PS.SWITCH_ON_DISABLED),
    (0x0021, PS.READY_TO_SWITCH_ON),
    (0x0023, PS.SWITCHED_ON),
    (0x0027, PS.OPERATION_ENABLED),
    (0x0007, PS.QUICK_STOP_ACTIVE),
    (0x000F, PS.FAULT_REACTION_ACTIVE),
    (0x0008, PS.FAULT),
]


@pytest.mark.parametrize(("sw", "state"), CANONICAL)
def test_statusword_states(sw: int, state: PS) -> None:
    assert p.power_state(sw) == state
    assert p.power_state(sw | 0x0210) == state  # voltage enabled, remote
    assert p.power_state(statusword_for(state)) == state


@given(st.sampled_from(CANONICAL), st.integers(0, 0xFFFF))
def test_statusword_ignores_dont_care_bits(case: tuple[int, PS], noise: int) -> None:
    sw, state = case
    mask = (
        0x4F if state in (PS.NOT_READY, PS.SWITCH_ON_DISABLED, PS.FAULT, PS.FAULT_REACTION_ACTIVE) else 0x6F
    )
    assert p.power_state(sw | (noise & ~mask & 0xFFFF)) == state


def test_unknown_statusword() -> None:
    assert p.power_state(0x0001) == PS.UNKNOWN


@pytest.mark.parametrize(
    "start", [s for s in PS if s not in (PS.UNKNOWN, PS.NOT_READY, PS.FAULT_REACTION_ACTIVE)]
)
@pytest.mark.parametrize(
    "target", [PS.SWITCHED_ON, PS.OPERATION_ENABLED, PS.SWITCH_ON_DISABLED, PS.QUICK_STOP_ACTIVE]
)
def test_next_controlword_reaches_every_target(start: PS, target: PS) -> None:
    state, cw = start, p.CW_DISABLE_VOLTAGE
    for _ in range(8):
        if p.reached(state, target):
            break
        new_cw = p.next_controlword(state, target, cw)
        state, cw = transition(state, new_cw, cw), new_cw
    assert p.reached(state, target), (start, target, state)


def test_transitions() -> None:
    assert transition(PS.SWITCH_ON_DISABLED, p.CW_SHUTDOWN, 0) == PS.READY_TO_SWITCH_ON
    assert transition(PS.READY_TO_SWITCH_ON, p.CW_SWITCH_ON, 0) == PS.SWITCHED_ON
    assert transition(PS.SWITCHED_ON, p.CW_ENABLE_OPERATION, 0) == PS.OPERATION_ENABLED
    assert transition(PS.OPERATION_ENABLED, p.CW_QUICK_STOP, 0) == PS.QUICK_STOP_ACTIVE
    assert transition(PS.OPERATION_ENABLED, p.CW_DISABLE_VOLTAGE, 0) == PS.SWITCH_ON_DISABLED
    assert transition(PS.OPERATION_ENABLED, p.CW_SWITCH_ON, 0) == PS.SWITCHED_ON
    assert transition(PS.SWITCH_ON_DISABLED, p.CW_ENABLE_OPERATION, 0) == PS.SWITCH_ON_DISABLED
    assert transition(PS.FAULT, p.CW_FAULT_RESET, 0) == PS.SWITCH_ON_DISABLED
    assert transition(PS.FAULT, p.CW_FAULT_RESET, p.CW_FAULT_RESET) == PS.FAULT  # no edge
    assert transition(PS.FAULT, p.CW_FAULT_RESET, 0, can_reset=False) == PS.FAULT
    assert p.next_controlword(PS.FAULT, PS.OPERATION_ENABLED, 0) == p.CW_FAULT_RESET
    assert p.next_controlword(PS.FAULT, PS.OPERATION_ENABLED, p.CW_FAULT_RESET) == p.CW_DISABLE_VOLTAGE
    assert p.next_controlword(PS.OPERATION_ENABLED, PS.SWITCH_ON_DISABLED, 0x0F) == p.CW_DISABLE_VOLTAGE
    assert p.next_controlword(PS.FAULT, PS.QUICK_STOP_ACTIVE, 0) == p.CW_QUICK_STOP  # no reset on stop


# ---------------------------------------------------------------- scaling


def test_torque_scaling() -> None:
    assert p.torque_to_permille(2.0, 10_000) == 200
    assert p.permille_to_torque(200, 10_000) == 2.0
    assert p.torque_to_permille(2.0, 10_000, gear_ratio=10.0) == 20  # the motor gives tau / gear
    assert p.permille_to_torque(20, 10_000, gear_ratio=10.0) == pytest.approx(2.0)
    assert p.torque_to_permille(1e9, 10_000) == p.I16_MAX
    assert p.torque_to_permille(-1e9, 10_000) == p.I16_MIN
    assert p.torque_to_permille(math.inf, 10_000) == p.I16_MAX
    assert p.torque_to_permille(math.nan, 10_000) == 0


def test_position_and_velocity_scaling() -> None:
    assert p.counts_to_rad(16384, 16384) == pytest.approx(2 * math.pi)
    assert p.counts_to_rad(16384, 16384, gear_ratio=4.0) == pytest.approx(math.pi / 2)
    assert p.rad_to_counts(2 * math.pi, 16384) == 16384
    assert p.rad_to_counts(1e7, 16384) == p.wrap_i32(math.floor(1e7 * 16384 / (2 * math.pi)))
    assert p.wrap_i32(p.I32_MAX + 1) == p.I32_MIN
    assert p.velocity_to_radps(16384, 16384.0) == pytest.approx(2 * math.pi)
    assert p.velocity_to_radps(60, 60.0) == pytest.approx(2 * math.pi)  # rpm
    assert p.radps_to_velocity(2 * math.pi, 16384.0) == 16384


@given(st.floats(-300.0, 300.0), st.integers(100, 100_000))
def test_torque_round_trip_within_half_a_per_mille(tau: float, rated: int) -> None:
    permille = p.torque_to_permille(tau, rated)
    if p.I16_MIN < permille < p.I16_MAX:
        assert abs(p.permille_to_torque(permille, rated) - tau) <= 0.5 * rated * 1e-6 + 1e-12


# ---------------------------------------------------------------- bus load


def test_frame_bits_and_cycle() -> None:
    assert (p.frame_bits(0), p.frame_bits(1), p.frame_bits(4), p.frame_bits(8)) == (55, 65, 95, 135)
    assert p.cycle_bits(2) == 705  # SYNC + 2 x (RPDO1 + TPDO1 + TPDO2)


def test_bus_load_figures() -> None:
    assert p.bus_load(500, 1_000_000, 2) == pytest.approx(0.3525)
    assert p.bus_load(1000, 1_000_000, 2) == pytest.approx(0.705)
    assert p.bus_load(1000, 500_000, 2) > 1.0
    assert p.bus_load(500, 1_000_000, 2, heartbeat_ms=20) == pytest.approx(0.3525 + 3 * 65 * 50 / 1e6)
    assert p.check_bus_load(500, 1_000_000, 2) == pytest.approx(0.3525)
    with pytest.raises(ValueError, match=r"141% at 1000 Hz on 500 kbit/s with 2 drives exceeds 80%"):
        p.check_bus_load(1000, 500_000, 2)


# ---------------------------------------------------------------- decoders never raise

frames = st.tuples(st.integers(0, 0x1FFF_FFFF), st.binary(max_size=8))


@given(frames)
def test_master_decoder_never_raises(frame: tuple[int, bytes]) -> None:
    cob, data = frame
    ev = p.decode(cob, data, NODES)
    assert isinstance(ev, (p.Heartbeat, p.Emcy, p.Tpdo1, p.Tpdo2, p.Sdo, p.Malformed, p.Foreign))
    ours = cob <= 0x7FF and cob & 0x7F in NODES
    func = cob & 0x780
    if ours and func in (p.COB_TPDO1, p.COB_EMCY) and len(data) != 8:
        assert isinstance(ev, p.Malformed)
    if ours and func == p.COB_TPDO2 and len(data) != 4:
        assert isinstance(ev, p.Malformed)


@given(frames)
def test_device_decoder_never_raises(frame: tuple[int, bytes]) -> None:
    cob, data = frame
    req = p.decode_request(cob, data, NODES, 0x7F)
    assert isinstance(req, (p.NmtCommand, p.SyncFrame, p.Rpdo, p.Sdo, p.Heartbeat, p.Malformed, p.Foreign))


@given(st.integers(0, 0x1FFF_FFFF), st.binary(max_size=8))
def test_error_frame_decoder_never_raises(cls: int, data: bytes) -> None:
    assert p.decode_error_frame(cls, data).text.startswith("CAN error")


@given(st.integers(0, 0xFFFF), st.integers(p.I32_MIN, p.I32_MAX), st.integers(p.I16_MIN, p.I16_MAX))
def test_tpdo1_round_trip(sw: int, pos: int, torque: int) -> None:
    f = p.tpdo1(2, sw, pos, torque)
    assert p.decode(f.cob_id, f.data, NODES) == p.Tpdo1(2, sw, pos, torque)


@given(st.integers(0, 0xFFFF), st.integers(0, 255), st.sampled_from([1, 2, 4]), st.integers(0, 0xFFFF_FFFF))
def test_sdo_download_round_trip(idx: int, sub: int, size: int, value: int) -> None:
    value &= (1 << 8 * size) - 1
    f = p.sdo_download(1, idx, sub, value, size)
    req = p.decode_request(f.cob_id, f.data, NODES, 0x7F)
    assert req == p.Sdo(1, "download", idx, sub, value.to_bytes(size, "little"))
