"""candump log parsing: golden lines, round trip, and garbage never raising."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st
from wmr.drivers.candump import LoggedFrame, ParseError, format_line, parse_line, parse_log


def test_golden_lines() -> None:
    f = parse_line("(1436509052.249713) can0 123#DEADBEEF")
    assert f == LoggedFrame(1436509052.249713, "can0", 0x123, bytes.fromhex("DEADBEEF"))
    ext = parse_line("(1.5) vcan0 1F334455#1122334455667788")
    assert isinstance(ext, LoggedFrame) and ext.is_extended and ext.arbitration_id == 0x1F334455
    sync = parse_line("(2.000000) can0 080#")
    assert isinstance(sync, LoggedFrame) and sync.data == b""
    rtr = parse_line("(3.0) can0 701#R")
    assert isinstance(rtr, LoggedFrame) and rtr.is_remote
    err = parse_line("(4.0) can0 20000040#0000000000000000")
    assert isinstance(err, LoggedFrame) and err.is_error and err.arbitration_id == 0x40
    fd = parse_line("(5.0) can0 123##1" + "00" * 12)
    assert isinstance(fd, LoggedFrame) and fd.is_fd and len(fd.data) == 12
    assert parse_line("   ") is None and parse_line("# comment") is None


def test_errors_name_the_line() -> None:
    items = list(
        parse_log(
            [
                "(1.0) can0 123#00",
                "garbage",
                "(x) can0 123#00",
                "(1.0) can0 12#00",
                "(1.0) can0 123#0",
                "(1.0) can0 123#" + "00" * 9,
            ]
        )
    )
    assert isinstance(items[0], LoggedFrame)
    errors = [i for i in items if isinstance(i, ParseError)]
    assert [e.line_no for e in errors] == [2, 3, 4, 5, 6]


def test_round_trip() -> None:
    for line in (
        "(1436509052.249713) can0 123#DEADBEEF",
        "(1.500000) can1 1F334455#11",
        "(2.000000) can0 080#",
        "(4.000000) can0 20000040#0000000000000000",
    ):
        f = parse_line(line)
        assert isinstance(f, LoggedFrame)
        assert parse_line(format_line(f)) == f


@given(st.text(max_size=80))
def test_any_text_is_a_frame_an_error_or_nothing(text: str) -> None:
    item = parse_line(text, 7)
    assert item is None or isinstance(item, LoggedFrame | ParseError)
