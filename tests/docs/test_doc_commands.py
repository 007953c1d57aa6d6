"""Every `wmr ...` command that README.md and docs/*.md show runs, and exits as the docs say.

What is a command shown: a line of a fenced ```sh / ```bash / ```shell / ```console block, or of a
plain ``` block (where the docs list commands inline), whose program is `wmr` (`wmr`, `.venv/bin/wmr`,
`/opt/wmr/.venv/bin/wmr`, after `sudo -u USER`; each part of `a && b`), followed by a `wmr`
subcommand (so `wmr sim: configuration error ...`, an output line, is not one). In a console block
only the `$ ` lines are commands. Commands in prose (`wmr run` inline) are references, not run.

How each runs, in a temporary working directory per document (the documents in order, the commands
in their order), its time bounded (COMMAND_TIMEOUT_S):

- as shown, as `python -m wmr` (the `wmr` command);
- commands that run until Ctrl-C (`wmr run`, a live `wmr telemetry`, `wmr foxglove`) get
  `--duration 1`; `wmr foxglove` without `--port` gets `--port 0` (any free one); `wmr teleop`, in a
  terminal (a pty), gets `q` after 2 s;
- commands the docs show taking long run in the shortened form of SHORTENED (printed);
- commands that need a running robot (`wmr cmd`, a live `wmr telemetry`, `wmr teleop`, `wmr foxglove`)
  get a `wmr run` on the simulated robot in the background (the docs' `wmr run ... &` is that one),
  at 100 Hz, on loopback with scouting off: robot `sim` over TCP, standing at the origin (trajectory
  `hold`: a robot waiting for paths), and robot `wmr-1` over mutual TLS with access control, for the
  commands with `--tls-ca`. `--connect` is added (the default endpoint) or its address replaced
  (ENDPOINTS), and a robot id of an example fleet is mapped to one of these (ROBOT_IDS);
- paths only the robot has (`/etc/wmr/`, `/var/lib/wmr/`) are the working directory's (`etc/wmr/`,
  `var/lib/wmr/`), and `sudo -u USER` is dropped;
- the files the commands read are made before the command that needs them, as PLACEHOLDERS says
  (unless an earlier command made them: `wmr run --record run.mcap` before `wmr replay run.mcap`);
  another program's command whose work the next ones need (`scp` a recording) is done by the test,
  as EMULATED says; the others (`make`, `sudo install`, `canplayer`) are not wmr's, and not run.

The exit expected: EXPECTED when the docs show it in prose or output; else the first `exit N` in the
command's comment (`# exit 0: identical`); else 0. The test fails on any other exit, and lists all
the failing commands (not just the first) with the end of their output.
"""

from __future__ import annotations

import contextlib
import os
import pty
import re
import select
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
DOCS = ["README.md", *(f"docs/{p.name}" for p in sorted((ROOT / "docs").glob("*.md")))]
WMR = [sys.executable, "-m", "wmr"]
SUBCOMMANDS = ("run", "check-config", "sim", "decode", "telemetry", "cmd", "teleop", "foxglove", "replay")
SUBCOMMANDS += ("export-can", "certs", "--version", "--help")
SHELL_FENCES = {"sh", "bash", "shell", "console", ""}
COMMAND_TIMEOUT_S = 90.0
ROBOT_PATHS = {"/etc/wmr/": "etc/wmr/", "/var/lib/wmr/": "var/lib/wmr/"}
KEPT = ROOT / "tests" / "data" / "emulated-2s.mcap"

#: (document, the command as shown) -> (what runs instead, why). Commands the docs show taking long.
SHORTENED: dict[tuple[str, str], tuple[str, str]] = {
    ("README.md", "wmr sim --paper --plot out/"): (
        "wmr sim --scenario paper-circle --controller eso-asmc --plot out/",
        "the paper's six runs and their figures take 10-20 s: one run's figures",
    ),
    ("README.md", "wmr sim --monte-carlo 200 --seed 1"): (
        "wmr sim --monte-carlo 4 --seed 1 --duration 2",
        "200 draws x 4 controllers x 20 s take minutes",
    ),
    ("docs/estimation.md", "wmr run --config sim-0.yaml --duration 20 --no-status --json"): (
        "wmr run --config sim-0.yaml --duration 1 --no-status --json",
        "20 s of real time",
    ),
    ("docs/estimation.md", "wmr run --config sim-0.1.yaml --duration 20 --no-status --json"): (
        "wmr run --config sim-0.1.yaml --duration 1 --no-status --json",
        "20 s of real time",
    ),
    ("docs/replay.md", "wmr run --record sim.mcap --duration 5"): (
        "wmr run --record sim.mcap --duration 1",
        "5 s of real time",
    ),
    ("docs/replay.md", "wmr run --config configs/sim-emulated.yaml --record emu.mcap --duration 5"): (
        "wmr run --config configs/sim-emulated.yaml --record emu.mcap --duration 2",
        "5 s of real time",
    ),
    ("docs/telemetry.md", "wmr telemetry --record run.mcap --duration 30"): (
        "wmr telemetry --record run.mcap --duration 2",
        "30 s of real time",
    ),
}
#: (document, command as shown, fence) -> the exits allowed, and where the docs say so.
EXPECTED: dict[tuple[str, str, str], tuple[set[int], str]] = {
    (
        "docs/security.md",
        "wmr cmd wmr-1 estop --connect tls/10.0.0.11:7447 --tls-ca ca.crt --tls-cert dashboard.crt"
        " --tls-key dashboard.key",
        "",
    ): ({1}, "a viewer's command: no reply, 'with exit code 1'"),
    ("docs/replay.md", "wmr replay tests/data/emulated-2s.mcap --config tuned.yaml", "console"): (
        {1},
        "the output shown: DIVERGED (exit 1)",
    ),
    ("docs/replay.md", "wmr replay run.mcap", "console"): (
        {0, 1},
        "the output shown is a divergence of some run.mcap; this one is a fresh recording (identical)",
    ),
    ("docs/replay.md", "wmr replay run.mcap --config tuned.yaml", "sh"): (
        {0, 1},
        "'what the new gains change': 1 when they change the torques ('Exit ... 1 when something diverged')",
    ),
}
#: Other programs' commands the test does the work of, in their place in the docs: (doc, command) ->
#: (what it does here, in words; the work, in the working directory).
EMULATED: dict[tuple[str, str], tuple[str, Callable[[Path], object]]] = {
    ("docs/replay.md", "scp robot:/var/lib/wmr/run.mcap ."): (
        "carried off: var/lib/wmr/run.mcap copied to run.mcap",
        lambda cwd: shutil.copyfile(cwd / "var/lib/wmr/run.mcap", cwd / "run.mcap"),
    ),
}
#: Endpoints the docs show -> the test robot in their place.
ENDPOINTS = {
    "tcp/10.0.0.2:7447": "tcp",  # the fleet's zenohd router (docs/telemetry.md): the robot itself here
    "tls/10.0.0.11:7447": "tls",  # the robot wmr-1 of docs/security.md and docs/deploy.md
    "tls/10.0.0.5:7447": "tls",  # a robot over TLS (docs/foxglove.md)
}
#: Robot ids of example fleets -> the test robots'.
ROBOT_IDS = {"r7": "sim"}


# --------------------------------------------------------------------------- the docs' commands


@dataclass(frozen=True)
class DocCommand:
    doc: str
    line: int
    fence: str
    shown: str  # the command, program `wmr`, without prompt, comment or `sudo -u USER` (or an EMULATED one)
    comment: str
    background: bool = False


def _command(part: str) -> tuple[list[str], bool] | None:
    """The wmr command in one part of a shell line (program `wmr` first), and whether it is sent to
    the background (`&`); None when the part runs another program."""
    text = part.strip()
    background = text.endswith("&")
    try:
        tokens = shlex.split(text.rstrip("&"))
    except ValueError as exc:  # a wmr command the test cannot read is an error, not a skip
        assert not re.search(r"(^|[\s/])wmr\s", text), f"cannot read {text!r}: {exc}"
        return None
    if tokens[:1] == ["sudo"]:
        tokens = tokens[3:] if tokens[1:2] == ["-u"] else tokens[1:]
    if len(tokens) < 2 or Path(tokens[0]).name != "wmr" or tokens[1] not in SUBCOMMANDS:
        return None
    return ["wmr", *tokens[1:]], background


def doc_commands() -> list[DocCommand]:
    found: list[DocCommand] = []
    for doc in DOCS:
        fence: str | None = None
        held, start = "", 0  # a line continued with a backslash, and where it began
        for n, line in enumerate((ROOT / doc).read_text(encoding="utf-8").splitlines(), 1):
            m = re.match(r"^\s*```\s*(\S*)", line)
            if m:
                fence = None if fence is not None else m.group(1)
                continue
            if fence not in SHELL_FENCES:
                continue
            if line.rstrip().endswith("\\"):
                held, start = held + line.rstrip()[:-1] + " ", start or n
                continue
            text, n, held, start = (held + line).strip(), start or n, "", 0
            if fence == "console" and not text.startswith("$ "):
                continue  # output
            text = text.removeprefix("$ ")
            command, comment = text, ""
            m = re.search(r"\s#\s", text)
            if m:
                command, comment = text[: m.start()], text[m.end() :]
            for part in command.split("&&"):
                got = _command(part)
                if got is not None:
                    tokens, bg = got
                    found.append(DocCommand(doc, n, fence or "", shlex.join(tokens), comment.strip(), bg))
                elif (doc, part.strip()) in EMULATED:
                    found.append(DocCommand(doc, n, fence or "", part.strip(), comment.strip()))
    return found


def expected_exits(c: DocCommand) -> set[int]:
    if (c.doc, c.shown, c.fence) in EXPECTED:
        return EXPECTED[(c.doc, c.shown, c.fence)][0]
    m = re.search(r"\bexit (\d+)", c.comment)
    return {int(m.group(1))} if m else {0}


# --------------------------------------------------------------------------- the files they read


def _write(text: str) -> Callable[[Path, Context], None]:
    return lambda path, ctx: path.write_text(text, encoding="utf-8")


def _capture(path: Path, ctx: Context) -> None:
    from wmr.drivers.stargazer.protocol import MarkerPose, encode_report

    frames = [encode_report([MarkerPose(17 + i % 2, 10.0 * i, 12.5 * i, -8.0, 250.0)]) for i in range(6)]
    path.write_bytes(b"".join(frames))


def _candump(path: Path, ctx: Context) -> None:
    from wmr.runtime.record.export import export_can
    from wmr.runtime.record.reader import read_recording

    with path.open("w", encoding="utf-8") as out:
        export_can(read_recording(KEPT), out)


def _tuned(path: Path, ctx: Context) -> None:
    from wmr.runtime.record.reader import read_recording

    text = str(read_recording(KEPT).config["yaml"])
    assert "mu_max: 5.0," in text
    path.write_text(text.replace("mu_max: 5.0,", "mu_max: 1.51,"), encoding="utf-8")


def _sim_smoothing(value: float) -> Callable[[Path, Context], None]:
    def make(path: Path, ctx: Context) -> None:
        cfg = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text(encoding="utf-8"))
        cfg.setdefault("estimator", {})["output_smoothing_s"] = value
        cfg["telemetry"]["enabled"] = False
        path.write_text(yaml.safe_dump(cfg), encoding="utf-8")

    return make


def _copy(source: Callable[[Context], Path]) -> Callable[[Path, Context], None]:
    return lambda path, ctx: shutil.copyfile(source(ctx), path)


def _robot_yaml_installed(path: Path, ctx: Context) -> None:
    """configs/robot.yaml where the robot has it, with the certificates `sudo install` put beside it."""
    shutil.copyfile(ROOT / "configs" / "robot.yaml", path)
    (path.parent / "tls").mkdir(exist_ok=True)
    for name in ("ca.crt", "robot.crt", "robot.key"):
        shutil.copyfile(path.parent.parent.parent / "pki" / name, path.parent / "tls" / name)


_PATH_CSV = "# x,y in the map frame (m)\n0.0,0.0\n0.5,0.0\n1.0,0.25\n1.5,0.5\n2.0,0.5\n"
_SCENARIO = "name: my\nduration_s: 2.0\ntrajectory: {kind: circle}\nslip: {kind: paper}\n"

#: (document or "*", file) -> (how it is made, what it stands for). Made only when missing.
PLACEHOLDERS: dict[tuple[str, str], tuple[Callable[[Path, Context], None], str]] = {
    ("*", "my.yaml"): (_write(_SCENARIO), "a scenario: 2 s of the paper's circle and slip"),
    ("*", "my-path.csv"): (_write(_PATH_CSV), "a path from the origin, where the test's robot stands"),
    ("*", "square.csv"): (_write(_PATH_CSV), "likewise"),
    ("*", "capture.bin"): (_capture, "six StarGazer position frames (encode_report, the emulator's)"),
    ("*", "candump.log"): (_candump, "the CAN frames of tests/data/emulated-2s.mcap (export_can)"),
    ("*", "tuned.yaml"): (_tuned, "the configuration recorded in emulated-2s.mcap, asmc mu_max 5.0 -> 1.51"),
    ("*", "sim-0.yaml"): (_sim_smoothing(0.0), "configs/sim.yaml, output_smoothing_s 0, telemetry off"),
    ("*", "sim-0.1.yaml"): (_sim_smoothing(0.1), "configs/sim.yaml, output_smoothing_s 0.1, telemetry off"),
    ("*", "my-robot.yaml"): (_copy(lambda ctx: ROOT / "configs" / "robot.yaml"), "configs/robot.yaml"),
    **{
        ("*", f"{prefix}{name}"): (
            _copy(lambda ctx, n=name: ctx.pki / n),
            "the TLS robot's certificates (wmr certs)",
        )
        for prefix in ("", "configs/tls/", "certs/")
        for name in ("ca.crt", "dashboard.crt", "dashboard.key", "operator-alice.crt", "operator-alice.key")
    },
    ("docs/replay.md", "etc/wmr/robot.yaml"): (
        _copy(lambda ctx: ROOT / "configs" / "sim-emulated.yaml"),
        "the emulated robot stands in for the real one: its real drivers against device emulators",
    ),
    ("docs/deploy.md", "etc/wmr/robot.yaml"): (
        _robot_yaml_installed,
        "configs/robot.yaml with pki/'s ca.crt, robot.crt, robot.key in tls/ (the sudo install lines)",
    ),
}


# --------------------------------------------------------------------------- the robots


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Robot:
    """`wmr run` on the simulated robot in the background, ready once it said READY=1."""

    def __init__(
        self, name: str, base: Path, robot_id: str, telemetry: dict[str, object], **changes: object
    ) -> None:
        self.dir = base / f"robot-{name}"
        self.dir.mkdir()
        cfg = yaml.safe_load((ROOT / "configs" / "sim.yaml").read_text(encoding="utf-8"))
        cfg.update(changes)
        cfg["loop"]["rate_hz"] = 100  # a stand-in in the background: a fifth of the CPU
        self.port = _free_port()
        proto = "tls" if telemetry.get("tls") else "tcp"
        self.endpoint = f"{proto}/127.0.0.1:{self.port}"
        cfg["robot_id"] = robot_id
        cfg["telemetry"].update(telemetry, listen=[self.endpoint], required=True, multicast_scouting=False)
        (self.dir / "robot.yaml").write_text(yaml.safe_dump(cfg), encoding="utf-8")
        notify = self.dir / "notify.sock"
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(notify))
        self.sock.settimeout(60.0)
        env = {**os.environ, "NOTIFY_SOCKET": str(notify), "XDG_RUNTIME_DIR": str(self.dir)}
        self.log = (self.dir / "log.txt").open("w")
        args = ["run", "--config", str(self.dir / "robot.yaml"), "--no-status", "--duration", "600"]
        self.proc = subprocess.Popen([*WMR, *args], env=env, stdout=self.log, stderr=self.log, cwd=self.dir)
        while self.sock.recv(4096) != b"READY=1":
            pass

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.sock.close()
        self.log.close()


class Context:
    def __init__(self, base: Path) -> None:
        self.base = base
        self.pki = base / "pki"
        self._robots: dict[str, Robot] = {}

    def robot(self, kind: str) -> Robot:
        if kind not in self._robots:
            if kind == "tcp":
                # Standing at the origin, waiting for a path (cmd/path) or velocity commands, as a robot
                # handed paths does (configs/scenarios/path-replaced-halfway.yaml).
                self._robots[kind] = Robot("tcp", self.base, "sim", {}, trajectory={"kind": "hold"})
            else:
                from wmr.runtime.telemetry.certs import make_certs

                make_certs(self.pki)  # the names configs/robot.yaml expects: wmr-1, operator-alice, dashboard
                tls = {
                    "enabled": True,
                    "ca_file": str(self.pki / "ca.crt"),
                    "cert_file": str(self.pki / "robot.crt"),
                    "key_file": str(self.pki / "robot.key"),
                    "require_client_auth": True,
                }
                acl = {"enabled": True, "operators": ["operator-alice"], "viewers": ["dashboard"]}
                self._robots[kind] = Robot("tls", self.base, "wmr-1", {"tls": tls, "access_control": acl})
        return self._robots[kind]

    def close(self) -> None:
        for r in self._robots.values():
            r.close()


@pytest.fixture
def context(tmp_path: Path) -> Iterator[Context]:
    ctx = Context(tmp_path)
    try:
        yield ctx
    finally:
        ctx.close()


# --------------------------------------------------------------------------- running one


def _workdir(base: Path, doc: str) -> Path:
    d = base / doc.replace("/", "_").removesuffix(".md")
    if not d.exists():
        shutil.copytree(ROOT / "configs", d / "configs", ignore=shutil.ignore_patterns("__pycache__", "tls"))
        (d / "configs" / "tls").mkdir()
        (d / "tests" / "data").mkdir(parents=True)
        (d / "tests" / "data" / KEPT.name).symlink_to(KEPT)
        for robot_path in ROBOT_PATHS.values():
            (d / robot_path).mkdir(parents=True)
        (d / "run").mkdir()
    return d


def plan(c: DocCommand, ctx: Context) -> tuple[list[str], list[str]]:
    """The arguments that run (after `wmr`) and what was changed, said in words."""
    notes: list[str] = []
    text = c.shown
    if (c.doc, c.shown) in SHORTENED:
        text, why = SHORTENED[(c.doc, c.shown)]
        notes.append(f"shortened ({why})")
    for robot_path, local in ROBOT_PATHS.items():
        if robot_path in text:
            text = text.replace(robot_path, local)
            notes.append(f"{robot_path} -> {local}")
    args = shlex.split(text)[1:]
    sub = args[0]
    live_telemetry = sub == "telemetry" and "--plot" not in args
    if (sub == "run" or live_telemetry or sub == "foxglove") and "--duration" not in args:
        args += ["--duration", "1"]
        notes.append("runs until Ctrl-C: --duration 1")
    if sub == "foxglove" and "--port" not in args:
        args += ["--port", "0"]
        notes.append("--port 0")
    if sub in ("cmd", "teleop") and args[1] in ROBOT_IDS:
        notes.append(f"robot {args[1]} -> {ROBOT_IDS[args[1]]}")
        args[1] = ROBOT_IDS[args[1]]
    if sub in ("cmd", "teleop", "foxglove") or live_telemetry:
        if "--connect" in args:
            i = args.index("--connect") + 1
            kind = ENDPOINTS.get(args[i])
            assert kind is not None, f"{c.doc}:{c.line}: endpoint {args[i]} not in ENDPOINTS"
            robot = ctx.robot(kind)
            notes.append(f"{args[i]} -> the {kind} robot {robot.endpoint}")
            args[i] = robot.endpoint
        else:
            robot = ctx.robot("tls" if "--tls-ca" in args else "tcp")
            args += ["--connect", robot.endpoint]
            notes.append(f"--connect {robot.endpoint} (the test's robot)")
    return args, notes


OUTPUT_OPTIONS = ("--record", "--out", "--record-out")  # the file after one is written, not read


def _placeholders(c: DocCommand, args: list[str], cwd: Path, ctx: Context) -> list[str]:
    made = []
    for i, token in enumerate(args):
        if i and args[i - 1] in OUTPUT_OPTIONS:
            continue
        for key in ((c.doc, token), ("*", token)):
            if key in PLACEHOLDERS and not (cwd / token).exists():
                make, what = PLACEHOLDERS[key]
                (cwd / token).parent.mkdir(parents=True, exist_ok=True)
                try:
                    make(cwd / token, ctx)
                except Exception as exc:  # reported with the command, which then fails on its own
                    what = f"COULD NOT BE MADE ({what}): {type(exc).__name__}: {exc}"
                made.append(f"{token}: {what}")
                break
    return made


def _in_a_terminal(argv: list[str], cwd: Path, env: dict[str, str]) -> tuple[int, str]:
    """Run in a pty; press q after 2 s (the teleop's way out)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        argv, cwd=cwd, env=env, stdin=slave, stdout=slave, stderr=slave, start_new_session=True
    )
    os.close(slave)
    out: list[bytes] = []

    def drain() -> None:
        with contextlib.suppress(OSError):
            while True:
                ready, _, _ = select.select([master], [], [], 0.2)
                if ready:
                    chunk = os.read(master, 4096)
                    if not chunk:
                        return
                    out.append(chunk)
                elif proc.poll() is not None:
                    return

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    time.sleep(2.0)
    os.write(master, b"q")
    try:
        rc = proc.wait(COMMAND_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        rc = proc.wait()
    reader.join(2.0)
    os.close(master)
    return rc, b"".join(out).decode("utf-8", "replace")


def run_one(c: DocCommand, ctx: Context) -> tuple[int | None, str, list[str], float]:
    cwd = _workdir(ctx.base, c.doc)
    args, notes = plan(c, ctx)
    notes += _placeholders(c, args, cwd, ctx)
    env = {k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"}
    env["XDG_RUNTIME_DIR"] = str(cwd / "run")  # the robot locks of this directory's runs only
    t0 = time.monotonic()
    if args[0] == "teleop":
        notes.append("in a terminal: q after 2 s")
        rc, out = _in_a_terminal([*WMR, *args], cwd, env)
        return rc, out, [shlex.join(["wmr", *args]), *notes], time.monotonic() - t0
    try:
        done = subprocess.run(
            [*WMR, *args],
            cwd=cwd,
            env=env,
            capture_output=True,
            text=True,
            timeout=COMMAND_TIMEOUT_S,
            stdin=subprocess.DEVNULL,
        )
    except subprocess.TimeoutExpired as exc:
        out = (exc.stdout or b"").decode() if isinstance(exc.stdout, bytes) else str(exc.stdout or "")
        return None, out, [shlex.join(["wmr", *args]), *notes], time.monotonic() - t0
    return (
        done.returncode,
        done.stdout + done.stderr,
        [shlex.join(["wmr", *args]), *notes],
        time.monotonic() - t0,
    )


# --------------------------------------------------------------------------- the tests


def test_the_commands_are_found() -> None:
    commands = doc_commands()
    shown = {(c.doc, c.shown) for c in commands}
    assert ("README.md", "wmr replay tests/data/emulated-2s.mcap") in shown
    assert ("docs/telemetry.md", "wmr cmd sim stop") in shown
    assert ("docs/deploy.md", "wmr check-config /etc/wmr/robot.yaml") in shown  # after sudo -u wmr
    assert not any(c.shown.startswith("wmr sim:") or c.shown.startswith("wmr run:") for c in commands)
    # Every table entry is a command the docs show (a stale entry is an error).
    for key in SHORTENED:
        assert key in shown, f"SHORTENED: {key} is not in the docs any more"
    for doc, text, fence in EXPECTED:
        assert any(c.doc == doc and c.shown == text and c.fence == fence for c in commands), (doc, text)
    for key in EMULATED:
        assert key in shown, f"EMULATED: {key} is not in the docs any more"
    for endpoint in ENDPOINTS:
        assert any(endpoint in c.shown for c in commands), f"ENDPOINTS: {endpoint} is not in the docs"


@pytest.mark.slow  # about 100-150 s: some 60 commands, two robots in the background
def test_every_documented_command_exits_as_documented(context: Context) -> None:
    failures: list[str] = []
    report: list[str] = []
    t_start = time.monotonic()
    for c in doc_commands():
        where = f"{c.doc}:{c.line}: {c.shown}"
        if c.background:  # `wmr run ... &`: the robot the next commands talk to
            context.robot("tcp")
            report.append(f"{where} &\n    the background robot: the test's robot sim (tcp) stands in for it")
            continue
        if (c.doc, c.shown) in EMULATED:
            what, work = EMULATED[(c.doc, c.shown)]
            work(_workdir(context.base, c.doc))
            report.append(f"{where}\n    not wmr: the test does its work ({what})")
            continue
        want = expected_exits(c)
        rc, out, how, dt = run_one(c, context)
        ran, notes = how[0], how[1:]
        line = f"{where}\n    ran: {ran}" + "".join(f"\n    - {n}" for n in notes)
        why = EXPECTED.get((c.doc, c.shown, c.fence), (set(), c.comment if "exit" in c.comment else ""))[1]
        line += f"\n    exit {rc} (expected {sorted(want)}{': ' + why if why else ''}) in {dt:.1f} s"
        report.append(line)
        if rc not in want:
            what = "timed out" if rc is None else f"exit {rc}"
            failures.append(f"{line}\n    FAILED: {what}\n    output: ...{out[-800:]}")
    total = time.monotonic() - t_start
    print("\n".join(report))
    print(f"{len(report)} documented commands in {total:.0f} s")
    assert not failures, f"{len(failures)} documented command(s) failed:\n\n" + "\n\n".join(failures)
