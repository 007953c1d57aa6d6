"""Tests of wmr.drivers.settings (bounds in metadata, errors naming the field) and wmr.drivers.registry."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import textwrap

import pytest
from wmr.drivers import registry
from wmr.drivers.errors import DriverConfigError
from wmr.drivers.settings import SettingError, check_settings, describe_settings, setting
from wmr.drivers.sim.fake.drives import FakeDriveSettings, FakeWheelDrives
from wmr.drivers.sim.fake.imu import FakeImuSettings
from wmr.drivers.sim.fake.ranges import FakeRangeSettings
from wmr.drivers.sim.fake.stargazer import FakeStarGazerSettings
from wmr.drivers.sim.world import SimWorld


@dataclasses.dataclass(frozen=True, slots=True)
class Demo:
    rate_hz: float = setting(10.0, unit="Hz", gt=0.0)
    count: int = setting(3, min=1, max=8)
    mode: str = setting("a", choices=("a", "b"))
    flag: bool = setting(False)
    gains: tuple[float, ...] = setting((1.0, 2.0), lt=10.0)
    boxes: tuple[tuple[float, ...], ...] = setting(((0.0, 1.0),), min=-5.0)

    def __post_init__(self) -> None:
        check_settings(self)


@dataclasses.dataclass(frozen=True)
class BadType:
    items: list[float] = dataclasses.field(default_factory=list)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"rate_hz": -1}, "rate_hz: expected > 0 Hz, got -1"),
        ({"rate_hz": "fast"}, "rate_hz: expected a number in Hz, got 'fast'"),
        ({"rate_hz": math.nan}, "rate_hz: expected a finite number, got nan"),
        ({"rate_hz": True}, "rate_hz: expected a number in Hz, got True"),
        ({"count": 9}, "count: expected >= 1 and <= 8, got 9"),
        ({"count": 2.0}, "count: expected an integer, got 2.0"),
        ({"mode": "c"}, "mode: expected one of 'a', 'b', got 'c'"),
        ({"flag": 1}, "flag: expected a boolean (true/false), got 1"),
        ({"gains": (1.0, 12.0)}, "gains[1]: expected < 10, got 12.0"),
        ({"gains": 3.0}, "gains: expected a list of numbers, got 3.0"),
        ({"boxes": ((0.0, -6.0),)}, "boxes[0][1]: expected >= -5, got -6.0"),
        ({"boxes": (1.0,)}, "boxes[0]: expected a list of numbers, got 1.0"),
    ],
)
def test_errors_name_the_field_and_what_was_expected(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(SettingError) as exc:
        Demo(**kwargs)  # type: ignore[arg-type]
    assert str(exc.value) == message
    assert isinstance(exc.value, DriverConfigError)
    assert exc.value.field == message.split(":")[0]


def test_check_normalises_ints_and_lists() -> None:
    d = Demo(rate_hz=5, gains=[1, 2, 3], boxes=[[1, 2], [3, 4]])  # type: ignore[arg-type]
    assert d.rate_hz == 5.0 and isinstance(d.rate_hz, float)
    assert d.gains == (1.0, 2.0, 3.0) and isinstance(d.gains, tuple)
    assert d.boxes == ((1.0, 2.0), (3.0, 4.0))


def test_unsupported_field_types_are_a_programming_error() -> None:
    with pytest.raises(TypeError, match="items"):
        check_settings(BadType())
    with pytest.raises(TypeError):
        setting([1.0])


def test_describe_settings() -> None:
    info = {i.name: i for i in describe_settings(Demo)}
    assert info["rate_hz"].kind == "float" and info["rate_hz"].unit == "Hz" and info["rate_hz"].gt == 0.0
    assert info["count"].kind == "int" and (info["count"].min, info["count"].max) == (1, 8)
    assert info["mode"].choices == ("a", "b")
    assert info["gains"].kind == "floats" and info["boxes"].kind == "float_rows"
    assert info["flag"].default is False


@pytest.mark.parametrize(
    ("cls", "kwargs", "field"),
    [
        (FakeStarGazerSettings, {"rate_hz": 0.0}, "rate_hz"),
        (FakeStarGazerSettings, {"dropout_prob": 1.5}, "dropout_prob"),
        (FakeStarGazerSettings, {"dead_zones": ((0.0, 0.0, 1.0),)}, "dead_zones[0]"),
        (FakeImuSettings, {"gyro_noise_radps": -0.1}, "gyro_noise_radps"),
        (FakeDriveSettings, {"counts_per_rev": 0}, "counts_per_rev"),
        (FakeRangeSettings, {"sensors": ((0.0, 0.0, 0.0, 4.0, 3.0),)}, "sensors[0][3]"),
        (FakeRangeSettings, {"sensors": ((0.0, 0.0, 0.0),)}, "sensors[0]"),
    ],
)
def test_backend_settings_check_themselves(cls: type, kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(SettingError) as exc:
        cls(**kwargs)
    assert exc.value.field == field
    assert str(exc.value).startswith(field + ": expected ")


@pytest.mark.parametrize(("kind", "backend"), sorted(registry.BACKENDS))
def test_every_backend_settings_have_valid_defaults(kind: str, backend: str) -> None:
    cls = registry.settings_type(kind, backend)
    assert dataclasses.is_dataclass(cls)
    for info in describe_settings(cls):
        assert info.doc, f"{cls.__name__}.{info.name} has no doc"
    cls()


# ---------------------------------------------------------------- registry


def test_registry_unknown_backend_lists_the_known_ones() -> None:
    with pytest.raises(
        DriverConfigError, match=r"unknown imu backend 'xsens'; known imu backends: emulated, fake, witmotion"
    ):
        registry.settings_type("imu", "xsens")
    with pytest.raises(
        DriverConfigError, match="known kinds: drives, position, imu, ranges, obstacle, touch"
    ):
        registry.known_backends("lidar")
    assert registry.known_backends("drives") == ["cia402", "emulated", "fake"]


def test_registry_create() -> None:
    world = SimWorld()
    d = registry.create("drives", "fake", FakeDriveSettings(), world=world, seed=4)
    assert isinstance(d, FakeWheelDrives)
    with pytest.raises(DriverConfigError, match="SimWorld"):
        registry.create("drives", "fake", FakeDriveSettings(), world=None, seed=0)
    with pytest.raises(DriverConfigError, match="needs FakeDriveSettings settings, got FakeImuSettings"):
        registry.create("drives", "fake", FakeImuSettings(), world=world)
    with pytest.raises(DriverConfigError, match="known position backends: emulated, fake, stargazer"):
        registry.create("position", "stargazer-serial", FakeStarGazerSettings(), world=world)


def test_registry_imports_backends_lazily() -> None:
    code = textwrap.dedent(
        """
        import sys
        from wmr.drivers import registry
        assert not [m for m in sys.modules if m.startswith("wmr.drivers.sim.")], "eager import"
        assert not [m for m in ("can", "serial", "zenoh") if m in sys.modules], "eager import"
        assert registry.known_backends("imu") == ["emulated", "fake", "witmotion"]
        assert "wmr.drivers.sim.fake.imu" not in sys.modules
        registry.settings_type("imu", "fake")
        assert "wmr.drivers.sim.fake.imu" in sys.modules
        assert "wmr.drivers.sim.fake.stargazer" not in sys.modules
        """
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
