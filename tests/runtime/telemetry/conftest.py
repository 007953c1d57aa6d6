"""Fixtures for the telemetry tests: real zenoh sessions on 127.0.0.1, bounded and always closed.

Every session here listens or connects on 127.0.0.1 only, with multicast scouting and gossip off,
on a port picked free for the test. Every session and node is closed by its fixture's finaliser,
and every test runs under a hard timeout (faulthandler dumps the stacks and exits on a hang).
"""

from __future__ import annotations

import faulthandler
import json
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from wmr.runtime.loop.commands import Command, CommandBox
from wmr.runtime.telemetry.config import TelemetryConfig, client_config
from wmr.runtime.telemetry.publisher import TelemetryNode

HARD_TIMEOUT_S = 60.0
ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(autouse=True)
def _hard_timeout() -> Iterator[None]:
    faulthandler.dump_traceback_later(HARD_TIMEOUT_S, exit=True)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_until(cond: Callable[[], bool], timeout_s: float = 3.0, step_s: float = 0.01) -> bool:
    # Returns as soon as cond() holds; the generous deadline (4x what a quiet machine needs) only matters
    # when something is wrong, and keeps a loaded 2-core CI machine from failing a correct run.
    end = time.monotonic() + 4.0 * timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(step_s)
    return cond()


@dataclass
class FakeLoop:
    """Stands in for the runtime loop: takes commands from the box and answers them."""

    box: CommandBox
    policy: Callable[[Command], tuple[bool, str]] = lambda c: (True, f"{c.name} applied")
    period_s: float = 0.002
    seen: list[Command] = field(default_factory=list)
    estops: int = 0
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> FakeLoop:
        self._thread = threading.Thread(target=self._run, name="fake-loop", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            items, estop = self.box.take()
            if estop:
                self.estops += 1
            for c in items:
                self.seen.append(c)
                ok, reason = self.policy(c)
                self.box.answer(c.token, ok, reason)
            time.sleep(self.period_s)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


@pytest.fixture
def make_node() -> Iterator[Callable[..., tuple[TelemetryNode, FakeLoop, str]]]:
    """``make_node(robot_id, **cfg_changes)`` -> (open node, running fake loop, its endpoint)."""
    made: list[tuple[TelemetryNode, FakeLoop]] = []

    def make(
        robot_id: str = "r1",
        status: Callable[[], dict[str, Any]] | None = None,
        policy: Callable[[Command], tuple[bool, str]] | None = None,
        **changes: Any,
    ) -> tuple[TelemetryNode, FakeLoop, str]:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        fields: dict[str, Any] = {"enabled": True, "listen": (endpoint,)}
        fields.update(changes)
        cfg = TelemetryConfig(**fields)
        box = CommandBox()
        loop = FakeLoop(box) if policy is None else FakeLoop(box, policy)
        node = TelemetryNode(
            cfg, robot_id, box, status or (lambda: {"safety": {"state": "ok", "reasons": []}})
        )
        made.append((node, loop))
        node.open()
        loop.start()
        return node, loop, endpoint

    yield make
    for node, loop in made:
        loop.stop()
        node.close()


@pytest.fixture
def client() -> Iterator[Callable[..., Any]]:
    """``client(endpoint, ...)`` -> an open zenoh client session (closed at the end of the test)."""
    import zenoh

    sessions: list[Any] = []

    def open_(*endpoints: str, **kwargs: Any) -> Any:
        s = zenoh.open(client_config(tuple(endpoints), **kwargs))
        sessions.append(s)
        return s

    yield open_
    for s in sessions:
        s.close()


@pytest.fixture
def router() -> Iterator[Callable[[], str]]:
    """``router()`` -> the endpoint of a zenoh router session in this process (a fleet's zenohd)."""
    import zenoh

    sessions: list[Any] = []

    def open_() -> str:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        cfg = {
            "mode": "router",
            "listen": {"endpoints": [endpoint]},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        }
        sessions.append(zenoh.open(zenoh.Config.from_json5(json.dumps(cfg))))
        return endpoint

    yield open_
    for s in sessions:
        s.close()


# ----------------------------------------------------------------------------------- certificates

_EXT = (
    "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature,keyEncipherment\n"
    "extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName={san}\n"
)


@dataclass(frozen=True)
class Pki:
    dir: Path
    ca: Path

    def cert(self, name: str) -> tuple[str, str]:
        return str(self.dir / f"{name}.crt"), str(self.dir / f"{name}.key")


def _run(cmd: list[str], cwd: Path) -> None:
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=30)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {r.stderr}")


def make_pki(d: Path, certs: dict[str, tuple[str, str]]) -> Pki:
    """A CA and one certificate per entry {file name: (common name, subjectAltName)}, as in docs/security.md."""
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    _run(
        ["openssl", "req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.crt", "-days", "2", "-subj", "/CN=wmr-test-ca",
         "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign"],
        d,
    )  # fmt: skip
    for name, (cn, san) in certs.items():
        _run(
            ["openssl", "req", *ec, "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={cn}"], d
        )
        (d / f"{name}.ext").write_text(_EXT.format(san=san))
        _run(
            ["openssl", "x509", "-req", "-in", f"{name}.csr", "-CA", "ca.crt", "-CAkey", "ca.key",
             "-CAcreateserial", "-out", f"{name}.crt", "-days", "2", "-extfile", f"{name}.ext"],
            d,
        )  # fmt: skip
    return Pki(d, d / "ca.crt")


@pytest.fixture(scope="session")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not on PATH: cannot make the test CA and certificates")
    d = tmp_path_factory.mktemp("pki")
    return make_pki(
        d,
        {
            "robot": ("r1", "DNS:localhost,IP:127.0.0.1"),
            "operator": ("op-alice", "DNS:op-alice"),
            "viewer": ("viewer-bob", "DNS:viewer-bob"),
            "stranger": ("mallory", "DNS:mallory"),
            "router": ("router", "DNS:localhost,IP:127.0.0.1"),
            "r2": ("r2", "DNS:r2"),
        },
    )


PYTHON = sys.executable
