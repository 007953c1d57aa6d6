"""The StarGazer protocol, pure: golden frames from the vendor documents, robustness of the decoder
(hypothesis), encoders, and the conversion to SI / REP-103 with hand-computed cases."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wmr.drivers.stargazer.protocol import (
    MAX_FRAME,
    Ack,
    DeadZone,
    DecodeError,
    MapId,
    MarkerPose,
    Message,
    Mounting,
    ParameterUpdate,
    PositionReport,
    Request,
    StarGazerDecoder,
    Unknown,
    Value,
    command,
    encode_report,
    from_pose,
    read_param,
    to_fix,
    write_param,
)

NAN = math.nan


def decode(data: bytes) -> list[Message]:
    return StarGazerDecoder().feed(data)


def one(data: bytes) -> Message:
    (msg,) = decode(data)
    return msg


# ---------------------------------------------------------------- golden frames

GOLDEN: list[tuple[bytes, Message]] = [
    (
        b"~^I2322|-131.56|+17.11|-25.64|171.98`",
        PositionReport("I", (MarkerPose(2322, -131.56, 17.11, -25.64, 171.98),), "fw209"),
    ),
    (
        b"~^F2322|-131.56|+17.11|-25.64|171.98`",
        PositionReport("F", (MarkerPose(2322, -131.56, 17.11, -25.64, 171.98),), "fw209"),
    ),
    (
        b"~^Z24836|12.00|-0.31|+4.02|205.10`",
        PositionReport("Z", (MarkerPose(24836, 12.0, -0.31, 4.02, 205.1),), "fw209"),
    ),
    (
        b"~^12322|-131.56|+17.11|-25.64|171.98`",
        PositionReport("I", (MarkerPose(2322, -131.56, 17.11, -25.64, 171.98),), "multi"),
    ),
    (
        b"~^22322|-131.56|+17.11|-25.64|171.98|2323|-130.02|+47.30|-26.01|172.40`",
        PositionReport(
            "I",
            (
                MarkerPose(2322, -131.56, 17.11, -25.64, 171.98),
                MarkerPose(2323, -130.02, 47.30, -26.01, 172.40),
            ),
            "multi",
        ),
    ),
    (
        b"~^I-131.56|+17.11|-25.64|2322`",
        PositionReport("I", (MarkerPose(2322, -131.56, 17.11, -25.64, NAN),), "fw2008"),
    ),
    (b"~*DeadZone`", DeadZone()),
    (b"~*Dead zone`", DeadZone()),
    (b"~*MAPID|24836`", MapId(24836)),
    (b"~!CalcStop`", Ack("CalcStop")),
    (b"~!CalcStart`", Ack("CalcStart")),
    (b"~!MarkHeight`", Ack("MarkHeight")),
    (b"~!MarkHeight|2200`", Ack("MarkHeight", "2200")),
    (b"~$MarkHeight|2200`", Value("MarkHeight", "2200")),
    (b"~$MarkType|HLD1L`", Value("MarkType", "HLD1L")),
    (b"~!ParameterUpdate`", ParameterUpdate()),
    (b"~#CalcStop`", Request("#", "CalcStop")),
    (b"~#MarkHeight|2200`", Request("#", "MarkHeight", "2200")),
    (b"~@Version`", Request("@", "Version")),
    (b"~*Hello`", Unknown("*Hello")),
    (b"~%something new`", Unknown("%something new")),
]
GOLDEN_STREAM = b"".join(frame for frame, _ in GOLDEN)
GOLDEN_MESSAGES = [msg for _, msg in GOLDEN]


@pytest.mark.parametrize(("frame", "expected"), GOLDEN, ids=[f.decode() for f, _ in GOLDEN])
def test_golden_frames(frame: bytes, expected: Message) -> None:
    dec = StarGazerDecoder()
    assert dec.feed(frame) == [expected]
    assert dec.malformed == 0 and dec.frames == 1


def test_fw2008_has_no_height() -> None:
    msg = one(b"~^I131.56|+17.11|-25.64|7`")
    assert isinstance(msg, PositionReport)
    assert msg.layout == "fw2008" and msg.markers[0].id == 7 and msg.markers[0].angle_deg == 131.56
    assert math.isnan(msg.markers[0].z_cm)


def test_golden_stream_split_at_every_point() -> None:
    for cut in range(len(GOLDEN_STREAM) + 1):
        dec = StarGazerDecoder()
        assert dec.feed(GOLDEN_STREAM[:cut]) + dec.feed(GOLDEN_STREAM[cut:]) == GOLDEN_MESSAGES


def test_byte_by_byte() -> None:
    dec = StarGazerDecoder()
    out: list[Message] = []
    for b in GOLDEN_STREAM:
        out += dec.feed(bytes([b]))
    assert out == GOLDEN_MESSAGES


# ---------------------------------------------------------------- robustness, by hand

GOOD = b"~^I2322|-131.56|+17.11|-25.64|171.98`"
GOOD_MSG = GOLDEN[0][1]


def test_garbage_before_a_frame_is_one_error() -> None:
    dec = StarGazerDecoder()
    out = dec.feed(b"\x00\xffjunk`" + GOOD)
    assert out == [DecodeError("7 byte(s) outside a frame", b"\x00\xffjunk`"), GOOD_MSG]
    assert dec.malformed == 1 and dec.skipped_bytes == 7


def test_line_ends_between_frames_are_ignored() -> None:
    dec = StarGazerDecoder()
    assert dec.feed(GOOD + b"\r\n" + GOOD + b"\n") == [GOOD_MSG, GOOD_MSG]
    assert dec.malformed == 0


def test_stx_inside_a_frame_restarts() -> None:
    dec = StarGazerDecoder()
    out = dec.feed(b"~^I2322|-131.5" + GOOD)
    assert [type(m) for m in out] == [DecodeError, PositionReport]
    assert out[1] == GOOD_MSG and dec.malformed == 1


def test_overlong_frame_dropped_and_counted_once() -> None:
    dec = StarGazerDecoder()
    out = dec.feed(b"~^I" + b"1" * 300 + b"`more junk" + GOOD)
    assert [type(m) for m in out] == [DecodeError, PositionReport]
    assert "longer" in out[0].reason  # type: ignore[union-attr]
    assert dec.malformed == 1


def test_frame_length_limit_is_exact() -> None:
    assert isinstance(one(b"~%" + b"a" * (MAX_FRAME - 1) + b"`"), Unknown)
    assert isinstance(one(b"~%" + b"a" * MAX_FRAME + b"`"), DecodeError)


@pytest.mark.parametrize(
    "frame",
    [
        b"~^I23\xc322|-131.56|+17.11|-25.64|171.98`",  # non-ASCII
        b"~^I2322|-131.56|+17.11\t|-25.64|171.98`",  # control character
        b"~`",  # empty
        b"~^`",
        b"~^I2322|abc|+17.11|-25.64|171.98`",
        b"~^I2322|nan|+17.11|-25.64|171.98`",
        b"~^I2322|1e2|+17.11|-25.64|171.98`",
        b"~^I2322|-131.56|+17.11|-25.64|`",
        b"~^I2322|-131.56|+17.11`",  # 3 fields
        b"~^I2322|-131.56|+17.11|-25.64|171.98|1`",  # 6 fields
        b"~^Q2322|-131.56|+17.11|-25.64|171.98`",  # unknown mode
        b"~^Ix322|-131.56|+17.11|-25.64|171.98`",  # bad id
        b"~^I-2322|-131.56|+17.11|-25.64|171.98`",
        b"~^I2322|-400.00|+17.11|-25.64|171.98`",  # angle out of range
        b"~^22322|-131.56|+17.11|-25.64|171.98`",  # two markers announced, one sent
        b"~^3|1|2|3|4`",
        b"~$MarkHeight`",  # a value without its value
        b"~!`",
        b"~*MAPID|x1`",
        b"~@Version|3`",
    ],
)
def test_invalid_frames_are_counted_and_the_next_is_decoded(frame: bytes) -> None:
    dec = StarGazerDecoder()
    out = dec.feed(frame + GOOD)
    assert isinstance(out[0], DecodeError) and out[1:] == [GOOD_MSG]
    assert dec.malformed == 1


def test_reset_forgets_a_partial_frame() -> None:
    dec = StarGazerDecoder()
    dec.feed(b"~^I2322|-13")
    dec.reset()
    assert dec.feed(b"1.56|+17.11|-25.64|171.98`" + GOOD) == [
        DecodeError("26 byte(s) outside a frame", b"1.56|+17.11|-25.64|171.98`"),
        GOOD_MSG,
    ]


# ---------------------------------------------------------------- robustness, hypothesis


def _report(id_: int, a: float, x: float, y: float, z: float, layout: str) -> bytes:
    return encode_report([MarkerPose(id_, a, x, y, z)], layout)


valid_frames = st.one_of(
    st.sampled_from([f for f, _ in GOLDEN]),
    st.builds(
        _report,
        st.integers(0, 99999),
        st.floats(-180, 180),
        st.floats(-5000, 5000),
        st.floats(-5000, 5000),
        st.floats(0, 999),
        st.sampled_from(["fw209", "multi", "fw2008"]),
    ),
)
no_stx = st.binary(max_size=40).map(lambda b: b.replace(b"~", b""))


def _check_counts(dec: StarGazerDecoder, out: list[Message]) -> None:
    assert dec.malformed == sum(isinstance(m, DecodeError) for m in out)


def _is_subsequence(small: list[Message], big: list[Message]) -> bool:
    it = iter(big)
    return all(any(m == b for b in it) for m in small)


@given(st.binary(max_size=600))
def test_random_bytes_never_raise(data: bytes) -> None:
    dec = StarGazerDecoder()
    out = dec.feed(data)
    _check_counts(dec, out)


@given(st.lists(st.one_of(valid_frames, st.binary(max_size=30)), max_size=12), st.data())
def test_split_anywhere_gives_the_same_messages(parts: list[bytes], data: st.DataObject) -> None:
    stream = b"".join(parts)
    whole = decode(stream)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    dec = StarGazerDecoder()
    out: list[Message] = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        out += dec.feed(stream[a:b])
    assert out == whole
    _check_counts(dec, out)


@given(st.lists(valid_frames, min_size=1, max_size=8), st.data())
def test_truncation_gives_a_prefix(frames: list[bytes], data: st.DataObject) -> None:
    stream = b"".join(frames)
    full = decode(stream)
    assert len(full) == len(frames) and not any(isinstance(m, DecodeError) for m in full)
    cut = data.draw(st.integers(0, len(stream)))
    part = decode(stream[:cut])
    assert part == full[: len(part)]


@given(st.lists(valid_frames, min_size=2, max_size=8), st.data())
def test_a_bit_flip_costs_at_most_its_own_frame(frames: list[bytes], data: st.DataObject) -> None:
    stream = bytearray(b"".join(frames))
    pos = data.draw(st.integers(0, len(stream) - 1))
    stream[pos] ^= 1 << data.draw(st.integers(0, 7))
    dec = StarGazerDecoder()
    out = dec.feed(bytes(stream) + GOOD)
    _check_counts(dec, out)
    ends = [sum(len(f) for f in frames[: i + 1]) for i in range(len(frames))]
    hit = next(i for i, e in enumerate(ends) if pos < e)
    expected = [m for i, f in enumerate(frames) if i != hit for m in decode(f)] + [GOOD_MSG]
    assert _is_subsequence(expected, out)
    assert out[-1] == GOOD_MSG


@given(st.lists(st.tuples(no_stx, valid_frames), max_size=8), no_stx)
def test_garbage_between_frames(pairs: list[tuple[bytes, bytes]], tail: bytes) -> None:
    stream = b"".join(g + f for g, f in pairs) + tail + GOOD
    dec = StarGazerDecoder()
    out = dec.feed(stream)
    good = [m for m in out if not isinstance(m, DecodeError)]
    assert good == [m for _, f in pairs for m in decode(f)] + [GOOD_MSG]
    runs = [g for g, _ in pairs] + [tail]
    assert dec.malformed == sum(1 for g in runs if g.replace(b"\r", b"").replace(b"\n", b""))


@given(st.lists(st.tuples(st.binary(max_size=40), valid_frames), max_size=8))
def test_valid_frames_survive_any_garbage(pairs: list[tuple[bytes, bytes]]) -> None:
    stream = b"".join(g + f for g, f in pairs)
    dec = StarGazerDecoder()
    out = dec.feed(stream)
    _check_counts(dec, out)
    assert _is_subsequence([m for _, f in pairs for m in decode(f)], out)


# ---------------------------------------------------------------- encoders


def test_encoders() -> None:
    assert command("CalcStop") == b"~#CalcStop`"
    assert command("SetEnd") == b"~#SetEnd`"
    assert read_param("MarkHeight") == b"~@MarkHeight`"
    assert write_param("MarkHeight", 2200) == b"~#MarkHeight|2200`"
    assert write_param("MarkType", "HLD2L") == b"~#MarkType|HLD2L`"
    assert write_param("MapMode", "Start") == b"~#MapMode|Start`"
    assert one(write_param("MarkMode", "Map")) == Request("#", "MarkMode", "Map")


@pytest.mark.parametrize("name", ["", "Calc Stop", "Calc`", "~x", "1abc", "Mark|Height", "é"])
def test_encoders_refuse_bad_names(name: str) -> None:
    for enc in (command, read_param):
        with pytest.raises(ValueError):
            enc(name)
    with pytest.raises(ValueError):
        write_param(name, 1)


@pytest.mark.parametrize("value", ["", "a|b", "a`", "~", "x\n", True])
def test_write_param_refuses_bad_values(value: str) -> None:
    with pytest.raises(ValueError):
        write_param("MarkType", value)


@pytest.mark.parametrize("layout", ["fw209", "multi", "fw2008"])
def test_encode_report_round_trips(layout: str) -> None:
    m = MarkerPose(2322, -131.56, 17.11, -25.64, 171.98)
    msg = one(encode_report([m], layout))
    assert isinstance(msg, PositionReport) and msg.layout == layout
    (got,) = msg.markers
    assert (got.id, got.angle_deg, got.x_cm, got.y_cm) == (2322, -131.56, 17.11, -25.64)
    assert math.isnan(got.z_cm) if layout == "fw2008" else got.z_cm == 171.98


def test_encode_report_refuses() -> None:
    m = MarkerPose(1, 0.0, 0.0, 0.0, 0.0)
    for bad in ([], [m, m, m]):
        with pytest.raises(ValueError):
            encode_report(bad, "multi")
    with pytest.raises(ValueError):
        encode_report([m], "fw3000")


# ---------------------------------------------------------------- conversion


def _fix(angle: float, x_cm: float, y_cm: float, conv: Mounting) -> tuple[float, float, float]:
    f = to_fix(MarkerPose(5, angle, x_cm, y_cm, 200.0), conv, 12.5)
    assert f.t_s == 12.5 and f.marker_id == 5
    return f.x_m, f.y_m, f.yaw_rad


@pytest.mark.parametrize(
    ("angle", "x_cm", "y_cm", "conv", "expected"),
    [
        (90.0, 100.0, -50.0, Mounting(), (1.0, -0.5, math.pi / 2)),
        # swap, then signs: (a, b) = (y, x) = (20, 10); x = -0.2, y = 0.1; yaw = -30 deg
        (30.0, 10.0, 20.0, Mounting(swap_xy=True, sign_x=-1, sign_angle=-1), (-0.2, 0.1, -math.pi / 6)),
        (45.0, 10.0, 20.0, Mounting(sign_y=-1), (0.1, -0.2, math.pi / 4)),
        (0.0, 0.0, 0.0, Mounting(angle_offset_rad=math.pi / 2), (0.0, 0.0, math.pi / 2)),
        # angle wraps: 170 + 20 deg = -170 deg
        (170.0, 0.0, 0.0, Mounting(angle_offset_rad=math.radians(20)), (0.0, 0.0, math.radians(-170))),
        # map frame: marker frame at (1, 2) turned 90 deg; (1, 0) in it is (1, 3) in the map
        (
            0.0,
            100.0,
            0.0,
            Mounting(map_x_m=1.0, map_y_m=2.0, map_yaw_rad=math.pi / 2),
            (1.0, 3.0, math.pi / 2),
        ),
        # sensor 0.2 m ahead of P, robot heading +y: P is 0.2 m behind (in -y) the sensor
        (90.0, 100.0, 0.0, Mounting(sensor_x_m=0.2), (1.0, -0.2, math.pi / 2)),
        # sensor turned 90 deg on the robot: sensor heading 90 deg -> robot heading 0; lever (0.1, 0.1)
        (
            90.0,
            50.0,
            50.0,
            Mounting(sensor_x_m=0.1, sensor_y_m=0.1, sensor_yaw_rad=math.pi / 2),
            (0.4, 0.4, 0.0),
        ),
        # all at once: map turned 180 deg at (2, 0); sensor (0.5, 0.25, 0) in the marker frame is
        # (1.5, -0.25, 180 deg) in the map; the sensor is 0.1 m ahead of P, P faces -x: P = (1.6, -0.25)
        (0.0, 50.0, 25.0, Mounting(map_x_m=2.0, map_yaw_rad=math.pi, sensor_x_m=0.1), (1.6, -0.25, math.pi)),
    ],
)
def test_to_fix_hand_computed(
    angle: float, x_cm: float, y_cm: float, conv: Mounting, expected: tuple[float, float, float]
) -> None:
    x, y, yaw = _fix(angle, x_cm, y_cm, conv)
    assert x == pytest.approx(expected[0], abs=1e-12)
    assert y == pytest.approx(expected[1], abs=1e-12)
    assert math.cos(yaw - expected[2]) == pytest.approx(1.0, abs=1e-12)
    assert -math.pi < yaw <= math.pi


finite = st.floats(-3.0, 3.0)
conventions = st.builds(
    Mounting,
    swap_xy=st.booleans(),
    sign_x=st.sampled_from([-1, 1]),
    sign_y=st.sampled_from([-1, 1]),
    sign_angle=st.sampled_from([-1, 1]),
    angle_offset_rad=finite,
    sensor_x_m=st.floats(-0.5, 0.5),
    sensor_y_m=st.floats(-0.5, 0.5),
    sensor_yaw_rad=finite,
    map_x_m=st.floats(-20, 20),
    map_y_m=st.floats(-20, 20),
    map_yaw_rad=finite,
)


@settings(max_examples=300)
@given(conventions, st.floats(-20, 20), st.floats(-20, 20), finite)
def test_from_pose_inverts_to_fix(conv: Mounting, x: float, y: float, phi: float) -> None:
    angle, x_cm, y_cm = from_pose(x, y, phi, conv)
    assert -180.0 <= angle <= 180.0
    f = to_fix(MarkerPose(1, angle, x_cm, y_cm, NAN), conv, 0.0)
    assert f.x_m == pytest.approx(x, abs=1e-9)
    assert f.y_m == pytest.approx(y, abs=1e-9)
    assert math.cos(f.yaw_rad - phi) == pytest.approx(1.0, abs=1e-12)
    assert math.sin(f.yaw_rad - phi) == pytest.approx(0.0, abs=1e-9)
