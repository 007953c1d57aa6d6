"""The config reader: every error names the key path and what was expected."""

from __future__ import annotations

from pathlib import Path

import pytest
from wmr.runtime.config.tools import ConfigError, Section, load_yaml_file, load_yaml_text


def test_float_reads_and_checks_range() -> None:
    s = Section({"a": 1, "b": 2.5}, "top")
    assert s.get_float("a") == 1.0
    with pytest.raises(ConfigError, match=r"^top\.b: expected <= 2 m, got 2\.5$"):
        s.get_float("b", max=2.0, unit="m")


@pytest.mark.parametrize(
    ("value", "fragment"),
    [
        ("x", "expected a number, got a string 'x'"),
        (True, "expected a number"),
        (None, "got nothing (null)"),
        (float("nan"), "finite"),
        ([1], "got a list"),
    ],
)
def test_float_rejects_wrong_types(value: object, fragment: str) -> None:
    with pytest.raises(ConfigError) as info:
        Section({"k": value}, "sec").get_float("k")
    assert info.value.path == "sec.k"
    assert fragment in str(info.value)


def test_missing_with_default_and_required() -> None:
    s = Section({}, "")
    assert s.get_float("x", 3.0) == 3.0
    with pytest.raises(ConfigError, match="^y: is required$"):
        s.get_str("y")


def test_unknown_key_is_an_error_listing_allowed() -> None:
    s = Section({"good": 1, "typo": 2}, "controller.asmc")
    s.get_float("good")
    with pytest.raises(ConfigError, match=r"controller\.asmc\.typo: unknown key; allowed here: good"):
        s.finish()


def test_choices_and_bool_and_floats() -> None:
    s = Section({"kind": "fal", "on": "yes", "pair": [1, "a"]}, "o")
    with pytest.raises(ConfigError, match="expected one of linear; got 'fal'"):
        s.get_str("kind", choices=["linear"])
    with pytest.raises(ConfigError, match="o.on: expected true or false"):
        s.get_bool("on")
    with pytest.raises(ConfigError, match=r"o\.pair\[1\]: expected a finite number"):
        s.get_floats("pair", length=2)


def test_section_must_be_a_mapping() -> None:
    with pytest.raises(ConfigError, match="plant: expected a mapping of keys, got a list"):
        Section({"plant": [1, 2]}, "").section("plant")


def test_yaml_syntax_error_names_line(tmp_path: Path) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text("a: 1\nb: [2, 3\n")
    with pytest.raises(ConfigError) as info:
        load_yaml_file(f)
    assert info.value.path.startswith(f"{f}:")
    assert "YAML syntax error" in str(info.value)


def test_missing_file_and_non_utf8(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_yaml_file(tmp_path / "nope.yaml")
    f = tmp_path / "bin.yaml"
    f.write_bytes(b"\xff\xfe\x00a")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_yaml_file(f)


def test_load_yaml_text_plain() -> None:
    assert load_yaml_text("a: [1, 2]", "t") == {"a": [1, 2]}
