"""WitMotion protocol: golden bytes built by hand, resynchronisation by one byte, robustness
(hypothesis: random bytes, truncation, bit flips, random splits) and encode/decode round trips."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wmr.drivers.witmotion import protocol as wp
from wmr.drivers.witmotion.protocol import (
    Acceleration,
    Angle,
    AngularRate,
    DecodeError,
    Magnetic,
    Measurement,
    Quaternion,
    Time,
    WitMotionDecoder,
)

G = 9.80665


def measurements(packets: list[wp.Packet]) -> list[wp.Packet]:
    return [p for p in packets if not isinstance(p, DecodeError)]


def errors(packets: list[wp.Packet]) -> list[DecodeError]:
    return [p for p in packets if isinstance(p, DecodeError)]


# ---------------------------------------------------------------------------------------- golden bytes

# 0x52, wz = 90 deg/s: raw = 90 / 2000 * 32768 = 1474.56 -> 1475 = 0x05C3; temperature 25.00 degC =
# 2500 = 0x09C4. SUM = 0x55 + 0x52 + 0xC3 + 0x05 + 0xC4 + 0x09 = 85 + 82 + 195 + 5 + 196 + 9 = 572
# = 0x23C -> low byte 0x3C.
GYRO_90 = bytes([0x55, 0x52, 0x00, 0x00, 0x00, 0x00, 0xC3, 0x05, 0xC4, 0x09, 0x3C])
# 0x53, yaw = -90 deg: raw = -90 / 180 * 32768 = -16384 = 0xC000; version 0x001F.
# SUM = 0x55 + 0x53 + 0xC0 + 0x1F = 85 + 83 + 192 + 31 = 391 = 0x187 -> 0x87.
ANGLE_YAW_M90 = bytes([0x55, 0x53, 0x00, 0x00, 0x00, 0x00, 0x00, 0xC0, 0x1F, 0x00, 0x87])
# 0x51, az = 1 g: raw = 32768 / 16 = 2048 = 0x0800; temperature 25.00 degC (0x09C4).
# SUM = 0x55 + 0x51 + 0x08 + 0xC4 + 0x09 = 85 + 81 + 8 + 196 + 9 = 379 = 0x17B -> 0x7B.
ACCEL_1G = bytes([0x55, 0x51, 0x00, 0x00, 0x00, 0x00, 0x00, 0x08, 0xC4, 0x09, 0x7B])


def test_golden_angular_rate() -> None:
    (p,) = wp.decode_all(GYRO_90)
    assert isinstance(p, AngularRate)
    assert p.wx == 0.0 and p.wy == 0.0
    assert p.wz == pytest.approx(math.radians(1475 * 2000 / 32768))
    assert math.degrees(p.wz) == pytest.approx(90.0, abs=2000 / 32768)
    assert p.temp_c == pytest.approx(25.0)
    assert wp.encode(AngularRate(0.0, 0.0, math.radians(90.0), 25.0)) == GYRO_90


def test_golden_angle() -> None:
    (p,) = wp.decode_all(ANGLE_YAW_M90)
    assert p == Angle(0.0, 0.0, -math.pi / 2, 0x1F)
    assert wp.encode(Angle(0.0, 0.0, math.radians(-90.0), 0x1F)) == ANGLE_YAW_M90


def test_golden_acceleration() -> None:
    (p,) = wp.decode_all(ACCEL_1G)
    assert isinstance(p, Acceleration)
    assert (p.ax, p.ay) == (0.0, 0.0)
    assert p.az == pytest.approx(G, rel=1e-12)
    assert wp.encode(Acceleration(0.0, 0.0, G, 25.0)) == ACCEL_1G


def test_golden_config_writes() -> None:
    assert wp.unlock() == bytes.fromhex("FF AA 69 88 B5")
    assert wp.save() == bytes.fromhex("FF AA 00 00 00")
    assert wp.set_rate(200) == bytes.fromhex("FF AA 03 0B 00")
    assert wp.set_rate(100) == bytes.fromhex("FF AA 03 09 00")
    assert wp.set_rate(10) == bytes.fromhex("FF AA 03 06 00")
    assert wp.set_baud(115200) == bytes.fromhex("FF AA 04 06 00")
    assert wp.set_baud(9600) == bytes.fromhex("FF AA 04 02 00")
    with pytest.raises(ValueError):
        wp.set_rate(300)
    with pytest.raises(ValueError):
        wp.set_baud(12345)
    assert wp.rate_from_code(0x0B) == 200.0
    assert wp.rate_from_code(wp.RATE_NONE) == 0.0
    assert wp.rate_from_code(0x7F) is None


def test_config_decoder_resyncs_and_reassembles() -> None:
    dec = wp.ConfigDecoder()
    stream = b"\x00\xff" + wp.unlock() + b"\xaa" + wp.set_rate(200) + wp.save()
    out = [w for i in range(len(stream)) for w in dec.feed(stream[i : i + 1])]
    assert out == [
        wp.ConfigWrite(wp.REG_KEY, wp.KEY_UNLOCK),
        wp.ConfigWrite(wp.REG_RRATE, 0x0B),
        wp.ConfigWrite(wp.REG_SAVE, 0),
    ]
    assert dec.junk_bytes == 3


def test_incremental_byte_by_byte() -> None:
    dec = WitMotionDecoder()
    out: list[wp.Packet] = []
    for b in ACCEL_1G + GYRO_90 + ANGLE_YAW_M90:
        out += dec.feed(bytes([b]))
    assert [type(p) for p in out] == [Acceleration, AngularRate, Angle]
    assert (dec.packets, dec.malformed, dec.resyncs, dec.pending) == (3, 0, 0, 0)


def test_bad_checksum_counted_and_next_packet_decoded() -> None:
    bad = GYRO_90[:-1] + bytes([GYRO_90[-1] ^ 0x01])
    dec = WitMotionDecoder()
    out = dec.feed(ACCEL_1G + bad + ANGLE_YAW_M90)
    assert errors(out) == [DecodeError("checksum", bad)]
    assert measurements(out) == wp.decode_all(ACCEL_1G + ANGLE_YAW_M90)
    assert (dec.malformed, dec.resyncs) == (1, 1)


def test_unknown_type_rejected_without_waiting_for_a_packet() -> None:
    dec = WitMotionDecoder()
    assert dec.feed(b"\x55\x99") == [DecodeError("unknown type 0x99", b"\x55\x99")]
    assert dec.pending == 0
    assert measurements(dec.feed(GYRO_90)) == wp.decode_all(GYRO_90)


def test_skipped_types_are_checked_and_skipped_whole() -> None:
    pressure = wp.frame_words(0x56, 1, 2, 3, 4)  # barometer packet of the WT901B: not decoded
    dec = WitMotionDecoder()
    out = dec.feed(pressure + GYRO_90)
    assert [type(p) for p in out] == [AngularRate]
    assert (dec.skipped, dec.malformed) == (1, 0)


# ---------------------------------------------------------------------------------------- resync by one byte


def test_resync_by_one_byte_after_a_truncated_packet() -> None:
    """A packet cut short (the device reset, a byte lost) is followed by good packets: the false
    candidate at its header spans into them. Skipping a whole packet from the false header would
    land in the middle of the first good packet and lose it; skipping one byte loses nothing."""
    truncated = GYRO_90[:4]  # 55 52 00 00
    stream = truncated + ACCEL_1G + ANGLE_YAW_M90
    dec = WitMotionDecoder()
    out = dec.feed(GYRO_90 + stream)
    assert measurements(out) == wp.decode_all(GYRO_90 + ACCEL_1G + ANGLE_YAW_M90)
    assert errors(out) == [DecodeError("checksum", stream[:11])]
    assert (dec.malformed, dec.resyncs, dec.skipped_bytes) == (1, 1, 4)
    # What a whole-packet resync would have done: restart inside ACCEL_1G and lose it.
    assert stream[11:].find(bytes([0x55])) > 0


def test_resync_by_one_byte_with_0x55_inside_data() -> None:
    """0x55 bytes inside data are the normal case: a stray 0x55 in front of packets whose data
    contain 0x55 must not make the decoder lose any of them."""
    p1 = wp.frame_words(wp.TYPE_ANGLE, 0x5555, 0x0055, 0x5500, 0x1F)  # roll, pitch, yaw words with 0x55
    p2 = wp.frame_words(wp.TYPE_ANGULAR_RATE, 0x5553, 0x0000, 0x55, 2500)
    assert p1.count(0x55) > 3 and p2.count(0x55) > 2
    stream = b"\x55" + p1 + b"\x55\x53" + p2 + GYRO_90
    dec = WitMotionDecoder()
    out = dec.feed(stream)
    assert measurements(out) == wp.decode_all(p1) + wp.decode_all(p2) + wp.decode_all(GYRO_90)
    assert dec.malformed == 2
    assert dec.resyncs == 1  # the decoder starts out of sync: the first rejection is no loss of sync


def test_junk_counted_once_per_run() -> None:
    dec = WitMotionDecoder()
    out = dec.feed(b"\x01\x02\x03" + GYRO_90 + b"\x04" * 5)  # leading bytes: not a loss of sync
    out += dec.feed(b"\x05" * 5 + GYRO_90 + b"\x06" + GYRO_90)
    assert errors(out) == [DecodeError("junk", b"\x04" * 5), DecodeError("junk", b"\x06")]
    assert (dec.malformed, dec.resyncs, dec.skipped_bytes, dec.packets) == (2, 2, 14, 3)


def test_reset_drops_a_partial_packet() -> None:
    dec = WitMotionDecoder()
    assert dec.feed(GYRO_90[:6]) == []
    assert dec.pending == 6
    dec.reset()
    assert dec.feed(ACCEL_1G) == wp.decode_all(ACCEL_1G)


# ---------------------------------------------------------------------------------------- hypothesis

i16 = st.integers(-32768, 32767)
WORD_TYPES = [
    wp.TYPE_ACCELERATION, wp.TYPE_ANGULAR_RATE, wp.TYPE_ANGLE, wp.TYPE_MAGNETIC, wp.TYPE_QUATERNION
]  # fmt: skip


@st.composite
def packet_bytes(draw: st.DrawFn) -> bytes:
    """One valid packet of a decoded type, with arbitrary data."""
    ptype = draw(st.sampled_from([*WORD_TYPES, wp.TYPE_TIME]))
    if ptype == wp.TYPE_TIME:
        return wp.frame(ptype, draw(st.binary(min_size=8, max_size=8)))
    return wp.frame_words(ptype, draw(i16), draw(i16), draw(i16), draw(i16))


clean_packet = packet_bytes().filter(lambda b: 0x55 not in b[1:])
streams = st.lists(packet_bytes(), min_size=1, max_size=12)
clean_streams = st.lists(clean_packet, min_size=3, max_size=12)


def _check_accounting(dec: WitMotionDecoder, fed: int) -> None:
    """Every byte fed is in a valid packet, was skipped, or is pending."""
    assert dec.skipped_bytes + wp.PACKET_LEN * (dec.packets + dec.skipped) + dec.pending == fed
    assert dec.pending < wp.PACKET_LEN


@given(st.binary(max_size=600), st.lists(st.integers(1, 64), max_size=20))
def test_random_bytes_never_raise(data: bytes, sizes: list[int]) -> None:
    dec = WitMotionDecoder()
    out: list[wp.Packet] = []
    pos = 0
    for n in [*sizes, len(data)]:
        out += dec.feed(data[pos : pos + n])
        pos += n
    assert all(isinstance(p, wp.Packet) for p in out)
    assert len(errors(out)) == dec.malformed
    assert dec.resyncs <= dec.malformed
    _check_accounting(dec, len(data))


@given(streams, st.data())
def test_random_splits_change_nothing(packets: list[bytes], data: st.DataObject) -> None:
    junk = data.draw(st.binary(max_size=30))
    stream = junk + b"".join(packets) + data.draw(st.binary(max_size=30))
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=15)))
    whole = WitMotionDecoder()
    expected = whole.feed(stream)
    split = WitMotionDecoder()
    got: list[wp.Packet] = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        got += split.feed(stream[a:b])
    assert measurements(got) == measurements(expected)
    assert [e.reason for e in errors(got)] == [e.reason for e in errors(expected)]
    counters = ("packets", "skipped", "malformed", "resyncs", "skipped_bytes", "pending")
    assert [getattr(split, c) for c in counters] == [getattr(whole, c) for c in counters]


@given(clean_streams, st.lists(st.binary(min_size=1, max_size=20).filter(lambda b: 0x55 not in b)))
def test_valid_packets_after_junk_all_decoded(packets: list[bytes], junks: list[bytes]) -> None:
    """Junk without a header byte between packets: every packet decoded, each junk run counted."""
    stream = bytearray()
    for k, pkt in enumerate(packets):
        if k < len(junks):
            stream += junks[k]
        stream += pkt
    dec = WitMotionDecoder()
    out = dec.feed(bytes(stream))
    assert measurements(out) == [wp.decode_all(p)[0] for p in packets]
    n_junk = len(junks[1 : len(packets)])  # junk before the first packet is no loss of sync
    assert dec.malformed == dec.resyncs == n_junk


@given(clean_streams, st.binary(max_size=80))
def test_valid_packets_after_arbitrary_garbage_decoded(packets: list[bytes], garbage: bytes) -> None:
    """Any garbage in front: it may hide at most the first packet (a false candidate that started
    in the garbage and happened to pass its checksum); all the later ones are decoded."""
    expected = [wp.decode_all(p)[0] for p in packets]
    dec = WitMotionDecoder()
    got = measurements(dec.feed(garbage + b"".join(packets)))
    assert got[len(got) - (len(expected) - 1) :] == expected[1:]
    _check_accounting(dec, len(garbage) + wp.PACKET_LEN * len(packets))


@given(clean_streams, st.data())
def test_truncated_packet(packets: list[bytes], data: st.DataObject) -> None:
    k = data.draw(st.integers(0, len(packets) - 1))
    keep = data.draw(st.integers(1, wp.PACKET_LEN - 1))
    stream = b"".join(packets[:k]) + packets[k][:keep] + b"".join(packets[k + 1 :])
    expected = [wp.decode_all(p)[0] for p in packets]
    dec = WitMotionDecoder()
    got = measurements(dec.feed(stream))
    assert got[:k] == expected[:k]
    tail = expected[k + 2 :]
    if tail:
        assert got[len(got) - len(tail) :] == tail
    _check_accounting(dec, len(stream))


@given(clean_streams, st.data())
def test_bit_flip(packets: list[bytes], data: st.DataObject) -> None:
    """A flipped bit always breaks its packet's checksum (a sum changes by +-2^j, never 0 mod 256):
    that packet is lost and counted, the ones before are decoded, the ones after its successor too."""
    stream = bytearray(b"".join(packets))
    pos = data.draw(st.integers(0, len(stream) - 1))
    stream[pos] ^= 1 << data.draw(st.integers(0, 7))
    k = pos // wp.PACKET_LEN
    expected = [wp.decode_all(p)[0] for p in packets]
    dec = WitMotionDecoder()
    got = measurements(dec.feed(bytes(stream)))
    assert got[:k] == expected[:k]
    tail = expected[k + 2 :]
    if tail:
        assert got[len(got) - len(tail) :] == tail
    assert dec.skipped_bytes > 0
    assert dec.malformed >= 1 or pos == 0  # a lost first header is leading junk, not malformed
    assert len(got) < len(expected)
    _check_accounting(dec, len(stream))


# ---------------------------------------------------------------------------------------- round trips


@given(st.sampled_from(WORD_TYPES), i16, i16, i16, i16)
def test_round_trip_bytes_words(ptype: int, w0: int, w1: int, w2: int, w3: int) -> None:
    raw = wp.frame_words(ptype, w0, w1, w2, w3)
    (p,) = wp.decode_all(raw)
    assert not isinstance(p, DecodeError)
    assert wp.encode(p) == raw


@given(st.binary(min_size=8, max_size=8))
def test_round_trip_bytes_time(payload: bytes) -> None:
    raw = wp.frame(wp.TYPE_TIME, payload)
    (p,) = wp.decode_all(raw)
    assert isinstance(p, Time)
    yy, mo, dd, hh, mi, ss, ms = struct.unpack("<BBBBBBH", payload)
    assert p == Time(yy, mo, dd, hh, mi, ss, ms)
    assert wp.encode(p) == raw


@settings(max_examples=50)
@given(
    st.floats(-15.9 * G, 15.9 * G), st.floats(-1999.0, 1999.0), st.floats(-179.9, 179.9),
    st.floats(-0.999, 0.999), st.floats(-300.0, 300.0), st.integers(-32768, 32767),
)  # fmt: skip
def test_round_trip_values(a: float, w_dps: float, ang_deg: float, q: float, temp: float, h: int) -> None:
    w = math.radians(w_dps)
    ang = math.radians(ang_deg)
    cases: list[tuple[Measurement, tuple[float, ...], float]] = [
        (Acceleration(a, -a, a / 2, temp), (a, -a, a / 2), wp.ACCEL_SCALE),
        (AngularRate(w, -w, w / 2, temp), (w, -w, w / 2), wp.GYRO_SCALE),
        (Angle(ang, ang / 2, -ang, 7), (ang, ang / 2, -ang), wp.ANGLE_SCALE),
        (Quaternion(q, -q, q / 2, 0.1), (q, -q, q / 2, 0.1), wp.QUAT_SCALE),
        (Magnetic(h, -h if h > -32768 else 0, 0, temp), (h, -h if h > -32768 else 0, 0), 1.0),
    ]
    for packet, values, scale in cases:
        (back,) = wp.decode_all(wp.encode(packet))
        assert type(back) is type(packet)
        fields = [getattr(back, f) for f in back.__dataclass_fields__][: len(values)]
        for got, want in zip(fields, values, strict=True):
            assert abs(got - want) <= scale / 2 + 1e-12
        if hasattr(back, "temp_c"):
            assert abs(back.temp_c - temp) <= 0.005 + 1e-9  # type: ignore[union-attr]
    tm = Time(25, 12, 31, 23, 59, 58, 999)
    assert wp.decode_all(wp.encode(tm)) == [tm]


def test_encode_saturates_and_refuses_nan() -> None:
    (p,) = wp.decode_all(wp.encode(Angle(0.0, 0.0, math.pi, 0)))
    assert isinstance(p, Angle)
    assert p.yaw == pytest.approx(32767 * math.pi / 32768)
    with pytest.raises(ValueError):
        wp.encode(AngularRate(math.nan, 0.0, 0.0, 25.0))
    with pytest.raises(ValueError):
        wp.frame(0x51, b"\x00" * 7)
