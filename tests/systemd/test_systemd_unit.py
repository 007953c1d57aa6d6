"""The shipped systemd unit, its drop-in example, the networkd and udev files.

The unit is checked by systemd itself (``systemd-analyze verify`` and ``security --offline``) when
systemd-analyze is on the PATH, and by parsing everywhere.
"""

from __future__ import annotations

import configparser
import json
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
SYSTEMD = ROOT / "systemd"
UNIT = SYSTEMD / "wmr-runtime.service"
DROP_IN_EXAMPLE = SYSTEMD / "wmr-runtime.service.d" / "override.conf.example"
NETWORK = SYSTEMD / "80-can0.network"
UDEV_RULES = SYSTEMD / "99-wmr.rules"
DEPLOY_DOC = ROOT / "docs" / "deploy.md"

SHIPPED_EXEC_START = "/opt/wmr/.venv/bin/wmr run --config /etc/wmr/robot.yaml"
MAX_EXPOSURE = 2.0

#: What `systemd-analyze security` may still flag, each needed and explained in docs/deploy.md.
ACCEPTED_EXPOSURES = {
    "SystemCallFilter=~@resources",  # sched_setscheduler (SCHED_FIFO), sched_setaffinity
    "RootDirectory=/RootImage=",  # runs from the host's /opt/wmr venv
    "SupplementaryGroups=",  # dialout, for the serial ports
    "PrivateDevices=",  # would hide /dev/ttyUSB*: DevicePolicy=closed instead
    "DeviceAllow=",  # char-ttyUSB, char-ttyACM (and char-rtc:r, added by ProtectClock=)
    "RestrictAddressFamilies=~AF_NETLINK",  # interface enumeration (zenoh), CAN link state
    "RestrictAddressFamilies=~AF_UNIX",  # journal, sd_notify
    "RestrictAddressFamilies=~…",  # AF_CAN counts as "exotic"
    "RestrictAddressFamilies=~AF_(INET|INET6)",  # zenoh
    "RestrictRealtime=",  # SCHED_FIFO
    "PrivateNetwork=",  # SocketCAN and zenoh live in the host's network namespace
    "PrivateUsers=",  # off: see the drop-in example
    "IPAddressDeny=",  # localhost (and the operator network in a drop-in)
}


# --- parsing ---------------------------------------------------------------------------------------


class _MultiDict(dict[str, Any]):
    """configparser storage that keeps repeated keys (systemd allows them) instead of the last one.

    While reading, configparser stores each option as a list of lines; a repeated option is
    appended, so that after reading the value is the assignments joined by newlines.
    """

    def __setitem__(self, key: str, value: Any) -> None:
        if isinstance(value, list) and key in self and isinstance(self[key], list):
            self[key].extend(value)
        else:
            super().__setitem__(key, value)


def parse_unit(path: Path) -> dict[str, dict[str, list[str]]]:
    """{section: {key: [value, ...]}}, every assignment of a repeated key in order (empty ones too)."""
    parser = configparser.ConfigParser(
        strict=False,
        interpolation=None,
        dict_type=_MultiDict,
        delimiters=("=",),
        comment_prefixes=("#", ";"),
        empty_lines_in_values=False,
    )
    parser.optionxform = str  # type: ignore[assignment,method-assign]  # systemd keys are case-sensitive
    parser.read_string(path.read_text(), source=str(path))
    return {
        section: {key: parser.get(section, key, raw=True).split("\n") for key in parser.options(section)}
        for section in parser.sections()
    }


def one(unit: dict[str, dict[str, list[str]]], section: str, key: str) -> str:
    values = unit[section][key]
    assert len(values) == 1, f"{key}= is set {len(values)} times: {values}"
    return values[0]


def words(unit: dict[str, dict[str, list[str]]], section: str, key: str) -> list[str]:
    return [w for value in unit[section].get(key, []) for w in value.split()]


@pytest.fixture(scope="module")
def unit() -> dict[str, dict[str, list[str]]]:
    return parse_unit(UNIT)


def test_parser_keeps_repeated_keys(tmp_path: Path) -> None:
    f = tmp_path / "x.service"
    f.write_text("[Service]\nDeviceAllow=a rw\n# c\nDeviceAllow=b r\nExecStart=\nExecStart=/bin/x %h\n")
    u = parse_unit(f)
    assert u["Service"]["DeviceAllow"] == ["a rw", "b r"]
    assert u["Service"]["ExecStart"] == ["", "/bin/x %h"]


def test_service_essentials(unit: dict[str, dict[str, list[str]]]) -> None:
    assert one(unit, "Service", "Type") == "notify"
    assert one(unit, "Service", "NotifyAccess") == "main"
    assert one(unit, "Service", "ExecStart") == SHIPPED_EXEC_START
    assert one(unit, "Service", "WatchdogSec") == "2s"
    assert one(unit, "Service", "Restart") == "on-failure"
    assert one(unit, "Service", "RestartSec") == "1s"
    assert "2" in words(unit, "Service", "RestartPreventExitStatus")  # config errors are not retried
    assert one(unit, "Service", "TimeoutStopSec") == "5s"
    assert one(unit, "Service", "KillSignal") == "SIGTERM"
    assert one(unit, "Unit", "StartLimitIntervalSec")
    assert int(one(unit, "Unit", "StartLimitBurst")) > 0
    assert one(unit, "Install", "WantedBy") == "multi-user.target"


def test_identity_and_real_time_limits(unit: dict[str, dict[str, list[str]]]) -> None:
    assert one(unit, "Service", "User") == "wmr"
    assert one(unit, "Service", "Group") == "wmr"
    assert "dialout" in words(unit, "Service", "SupplementaryGroups")
    assert one(unit, "Service", "LimitRTPRIO") == "90"
    assert one(unit, "Service", "LimitMEMLOCK") == "infinity"
    # The runtime sets SCHED_FIFO on its control thread itself; RestrictRealtime= would forbid it.
    assert "CPUSchedulingPolicy" not in unit["Service"]
    assert unit["Service"].get("RestrictRealtime", ["no"]) == ["no"]
    # Real time through the rlimit, not through a capability: the bounding set is empty.
    assert unit["Service"]["CapabilityBoundingSet"] == [""]


def test_sandbox_keeps_what_the_runtime_needs(unit: dict[str, dict[str, list[str]]]) -> None:
    service = unit["Service"]
    assert service.get("PrivateDevices", ["no"]) == ["no"]  # would hide /dev/ttyUSB*
    assert service.get("PrivateNetwork", ["no"]) == ["no"]  # SocketCAN, zenoh
    assert one(unit, "Service", "DevicePolicy") == "closed"
    allowed = {value.split()[0] for value in service["DeviceAllow"]}
    assert {"char-ttyUSB", "char-ttyACM"} <= allowed
    assert all(value.split()[1] == "rw" for value in service["DeviceAllow"])
    families = set(words(unit, "Service", "RestrictAddressFamilies"))
    assert {"AF_UNIX", "AF_CAN", "AF_INET", "AF_INET6"} <= families
    assert not any(f.startswith("~") for f in families)  # an allow list
    assert one(unit, "Service", "ProtectSystem") == "strict"
    assert one(unit, "Service", "StateDirectory") == "wmr"
    assert one(unit, "Service", "LogsDirectory") == "wmr"
    assert one(unit, "Service", "UMask") == "0077"
    assert one(unit, "Service", "IPAddressDeny") == "any"
    assert "localhost" in words(unit, "Service", "IPAddressAllow")
    filters = words(unit, "Service", "SystemCallFilter")
    assert "@system-service" in filters
    assert not any(w.lstrip("~") in {"@resources", "@memlock"} and w.startswith("~") for w in filters)
    for key in (
        "NoNewPrivileges",
        "ProtectHome",
        "PrivateTmp",
        "ProtectKernelTunables",
        "ProtectKernelModules",
        "ProtectKernelLogs",
        "ProtectControlGroups",
        "ProtectClock",
        "ProtectHostname",
        "LockPersonality",
        "MemoryDenyWriteExecute",
        "RestrictNamespaces",
        "RestrictSUIDSGID",
        "RemoveIPC",
    ):
        assert one(unit, "Service", key) == "yes", key
    assert one(unit, "Service", "ProtectProc") == "invisible"
    assert one(unit, "Service", "ProcSubset") == "pid"
    assert one(unit, "Service", "SystemCallArchitectures") == "native"


def test_drop_in_example_parses_and_resets_exec_start() -> None:
    drop_in = parse_unit(DROP_IN_EXAMPLE)
    exec_start = drop_in["Service"]["ExecStart"]
    assert exec_start[0] == ""  # the list is cleared before the new command
    assert all(v.startswith("/opt/wmr/.venv/bin/wmr run --config ") for v in exec_start[1:])


# --- systemd-analyze -------------------------------------------------------------------------------


def _systemd_analyze() -> str:
    exe = shutil.which("systemd-analyze")
    if exe is None:
        pytest.skip("systemd-analyze is not on the PATH (not a systemd host)")
    return exe


def _systemd_version(exe: str) -> int:
    out = subprocess.run([exe, "--version"], capture_output=True, text=True, check=True).stdout
    match = re.match(r"systemd (\d+)", out)
    assert match, out
    return int(match.group(1))


def _runnable_copy(tmp_path: Path, with_drop_in: bool) -> Path:
    """The unit (and its drop-in example) in tmp_path, ExecStart= pointing at a binary that exists.

    `verify` checks that the command exists; /opt/wmr is not installed on a build machine.
    """
    true = shutil.which("true") or "/bin/true"

    def runnable(text: str) -> str:
        return re.sub(
            r"^ExecStart=/opt/wmr/\.venv/bin/wmr(.*)$",
            lambda m: f"ExecStart={true}{m.group(1)}",
            text,
            flags=re.M,
        )

    copy = tmp_path / UNIT.name
    copy.write_text(runnable(UNIT.read_text()))
    assert one(parse_unit(copy), "Service", "ExecStart").startswith(true)
    if with_drop_in:
        d = tmp_path / f"{UNIT.name}.d"
        d.mkdir()
        (d / "override.conf").write_text(runnable(DROP_IN_EXAMPLE.read_text()))
    return copy


@pytest.mark.parametrize("with_drop_in", [False, True], ids=["unit", "unit+drop-in-example"])
def test_systemd_analyze_verify(tmp_path: Path, with_drop_in: bool) -> None:
    exe = _systemd_analyze()
    version = _systemd_version(exe)
    if version < 248:
        pytest.skip(f"the unit needs systemd >= 248 (PrivateIPC=, ProtectProc=), this host has {version}")
    copy = _runnable_copy(tmp_path, with_drop_in)
    # --recursive-errors=no: a non-zero status for warnings about this unit (and its drop-ins) only,
    # not about the host's other units.
    cmd = [exe, "verify", "--man=no", *(["--recursive-errors=no"] if version >= 250 else []), str(copy)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    ours = [
        line
        for line in (proc.stdout + proc.stderr).splitlines()
        if str(tmp_path) in line or UNIT.name in line or "override.conf" in line
    ]
    assert ours == [], "\n".join(ours)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _security(exe: str, unit_path: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [exe, "security", "--offline=yes", "--no-pager", *extra, str(unit_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_security_exposure_is_at_most_2(tmp_path: Path) -> None:
    exe = _systemd_analyze()
    proc = _security(exe, UNIT)
    assert proc.returncode == 0, proc.stderr
    match = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", proc.stdout)
    assert match, proc.stdout + proc.stderr
    exposure = float(match.group(1))
    assert exposure <= MAX_EXPOSURE, proc.stdout
    # The same through --threshold (exposure x 10), which an operator can use in a script.
    assert _security(exe, UNIT, f"--threshold={round(MAX_EXPOSURE * 10)}").returncode == 0
    # The drop-in example (operator network, CPUAffinity, ...) keeps the unit under the limit too.
    with_drop_in = _runnable_copy(tmp_path, with_drop_in=True)
    assert _security(exe, with_drop_in, f"--threshold={round(MAX_EXPOSURE * 10)}").returncode == 0


def test_every_remaining_exposure_is_accepted_and_documented() -> None:
    exe = _systemd_analyze()
    proc = _security(exe, UNIT, "--json=short")
    if proc.returncode != 0 and "--json" in proc.stderr:
        pytest.skip("this systemd-analyze has no --json for security")
    assert proc.returncode == 0, proc.stderr
    items = json.loads(proc.stdout)
    open_items = {item["name"] for item in items if item.get("exposure") not in (None, "0.0")}
    unexpected = open_items - ACCEPTED_EXPOSURES
    assert not unexpected, f"new exposures: close them or explain them in docs/deploy.md: {unexpected}"
    assert "RestrictRealtime=" in open_items  # the one exposure the runtime cannot do without
    doc = DEPLOY_DOC.read_text()
    for name in open_items:
        key = name.split("=")[0]
        assert key in doc, f"docs/deploy.md does not explain the remaining exposure {name}"


# --- networkd and udev -------------------------------------------------------------------------------


def test_can_network_file() -> None:
    net = parse_unit(NETWORK)
    assert one(net, "Match", "Name") == "can0"
    assert one(net, "CAN", "BitRate") == "1000000"
    assert one(net, "CAN", "RestartSec") == "100ms"
    assert one(net, "Link", "RequiredForOnline") == "no"


def test_can_network_keys_are_known_to_networkd() -> None:
    """Every key is in systemd-networkd's parser table (its binary holds them as "Section.Key")."""
    binary = next(
        (
            p
            for p in (Path("/lib/systemd/systemd-networkd"), Path("/usr/lib/systemd/systemd-networkd"))
            if p.exists()
        ),
        None,
    )
    if binary is None:
        pytest.skip("systemd-networkd is not installed")
    table = binary.read_bytes()
    net = parse_unit(NETWORK)
    for section, keys in net.items():
        for key in keys:
            assert f"\0{section}.{key}\0".encode() in table, f"[{section}] {key}= unknown to {binary}"


_UDEV_PAIR = re.compile(r'\s*([A-Z_]+(?:\{[^}]+\})?)\s*(==|!=|\+=|-=|:=|=)\s*"([^"]*)"\s*(?:,|$)')


def _udev_rules() -> list[dict[str, tuple[str, str]]]:
    rules = []
    for n, line in enumerate(UDEV_RULES.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        pos, rule = 0, {}
        while pos < len(line):
            m = _UDEV_PAIR.match(line, pos)
            assert m, f"99-wmr.rules:{n}: cannot parse at column {pos}: {line[pos:]!r}"
            rule[m.group(1)] = (m.group(2), m.group(3))
            pos = m.end()
        rules.append(rule)
    return rules


def test_udev_rules() -> None:
    rules = _udev_rules()
    links = {r["SYMLINK"][1]: r for r in rules if "SYMLINK" in r}
    assert set(links) == {"wmr-stargazer", "wmr-imu"}
    for rule in links.values():
        assert rule["SYMLINK"][0] == "+="
        assert rule["SUBSYSTEM"] == ("==", "tty")
        for attr in ("ATTRS{idVendor}", "ATTRS{idProduct}", "ATTRS{serial}"):
            assert rule[attr][0] == "=="
        assert rule["GROUP"] == ("=", "dialout")
        assert rule["MODE"] == ("=", "0660")
    can = [r for r in rules if r.get("KERNEL") == ("==", "can0")]
    assert can and can[0]["ATTR{tx_queue_len}"] == ("=", "1000")
