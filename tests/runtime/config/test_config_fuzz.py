"""Mutated configuration and scenario files (issue 10, "Done when"): every outcome of ``wmr
check-config`` and of ``wmr sim --scenario`` is exit 0, or exit 2 with one line under 300
characters; never a traceback, never the loader's "internal error" fallback (that would be a check
missing), each within 10 s and 500 MB.

In-process for speed: ``wmr.runtime.cli.main.main`` with argv, stdout and stderr captured. For scenarios the
simulation itself is replaced by a stub once the file is loaded (a valid but long scenario would
only measure the simulator; reading the file is what is under test). The subprocess tests with real
resource limits are in test_config_limits.py.

Mutations: deleting a key, swapping a value's type (null, bool, string, list, mapping, NaN, inf,
huge and negative numbers), adding unknown and duplicate keys, deep nesting, aliases (bombs,
recursive, undefined), YAML tags, and binary garbage inserted anywhere (also into a CSV profile).
"""

from __future__ import annotations

import contextlib
import io
import math
import resource
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from unittest import mock

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from wmr.runtime.cli import sim as sim_cli
from wmr.runtime.cli.main import main

ROOT = Path(__file__).resolve().parents[3]
CONFIGS = ROOT / "configs"
SENTINEL = "FUZZ_PAYLOAD_SENTINEL"
CSV = "t,x,y\n0,0,0\n1,1,0\n2,2,0.5\n3,3,1.5\n4,4,3\n"


def _base(name: str) -> Any:
    data = yaml.safe_load((CONFIGS / name).read_text(encoding="utf-8"))
    if name == "sim.yaml":  # a CSV profile too, so that its reading is fuzzed as well
        data["trajectory"] = {"kind": "csv", "file": "pts.csv"}
    return data


CONFIG_BASES = [_base("sim.yaml"), _base("robot.yaml")]
SCENARIO_BASES = [_base(f"scenarios/{n}.yaml") for n in ("paper-circle", "event-touch", "icy-patch-line")]
SCENARIO_BASES.append(
    {"name": "csv", "trajectory": {"kind": "csv", "file": "pts.csv"}, "slip": {"kind": "none"}}
)


def _bomb(depth: int) -> str:
    parts = ["&a0 [" + ", ".join(["lol"] * 9) + "]"]
    parts += [f"&a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, depth + 1)]
    return "[" + ", ".join(parts) + "]"


# Raw YAML put where a value was (flow style, so it fits a block or a flow context).
payloads = st.one_of(
    st.integers(19, 400).map(lambda n: "9" * n),
    st.integers(19, 400).map(lambda n: "-0x" + "f" * n),
    st.integers(50, 1500).map(lambda n: "[" * n + "]" * n),
    st.integers(50, 1500).map(lambda n: "{a: " * n + "1" + "}" * n),
    st.integers(1, 10).map(_bomb),
    st.sampled_from(
        [
            "&r [*r]",
            "&m {a: *m}",
            "*undefined",
            "[&x 1, *x, *x]",
            ".nan",
            "-.inf",
            "1.0e+400",
            "2024-13-45",
            "2024-02-30 25:61:00",
            "._",
            "190:20:30",
            "!!binary aGVsbG8=",
            "!!set {a, b}",
            "!!python/object/apply:os.system [echo]",
            "!custom 1",
            '"\\0\\x01"',
            "{[1, 2]: 3}",
            "{<<: 1}",
            "'" + "x" * 200_000 + "'",
        ]
    ),
)

values = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=20),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1.0, 0, 10**30, [], {}, [1, 2, 3], {"a": 1}]),
)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    if isinstance(node, dict):
        for key, value in node.items():
            yield (*prefix, key)
            yield from _paths(value, (*prefix, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield (*prefix, i)
            yield from _paths(value, (*prefix, i))


def _parent(root: Any, path: tuple[Any, ...]) -> Any:
    for step in path[:-1]:
        root = root[step]
    return root


@st.composite
def mutated(draw: st.DrawFn, bases: list[Any]) -> tuple[bytes, bytes]:
    """(YAML bytes, CSV bytes) of one base document after 1-3 mutations."""
    import copy

    data = copy.deepcopy(draw(st.sampled_from(bases)))
    payload: str | None = None
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(data))
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = _parent(data, path)
        op = draw(st.sampled_from(["delete", "swap", "unknown", "payload"]))
        if op == "delete":
            del parent[path[-1]]
        elif op == "swap":
            parent[path[-1]] = copy.deepcopy(draw(values))  # the constants are shared
        elif op == "unknown" and isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=12))] = copy.deepcopy(draw(values))
        elif op == "payload" and payload is None:
            parent[path[-1]] = SENTINEL
            payload = draw(payloads)
    text = yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
    if payload is not None:
        text = text.replace(SENTINEL, payload, 1)
    lines = text.splitlines(keepends=True)
    if draw(st.booleans()) and lines:  # a duplicate: a line copied just after itself
        i = draw(st.integers(0, len(lines) - 1))
        lines.insert(i + 1, lines[i])
    raw = "".join(lines).encode("utf-8")
    csv = CSV.encode()
    if draw(st.integers(0, 3)) == 0:  # binary garbage into the YAML or into the CSV profile
        garbage = draw(st.binary(min_size=1, max_size=64))
        if draw(st.booleans()):
            at = draw(st.integers(0, len(raw)))
            raw = raw[:at] + garbage + raw[at:]
        else:
            at = draw(st.integers(0, len(csv)))
            csv = csv[:at] + garbage + csv[at:]
    return raw, csv


class _Loaded(BaseException):  # not an Exception: no handler of the CLI may take it
    """Raised by the stand-in for the simulation: the scenario file was read and accepted."""


def _stub_run(*_args: object, **_kwargs: object) -> None:
    raise _Loaded


@contextlib.contextmanager
def _workdir() -> Iterator[Path]:
    path = Path(tempfile.mkdtemp(prefix="wmr-fuzz-"))
    try:
        (path / "tls").mkdir()  # robot.yaml's certificates: stand-ins for the check
        for name in ("ca.crt", "robot.crt", "robot.key"):
            (path / "tls" / name).write_text("placeholder\n")
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    with (
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
        mock.patch.object(sim_cli, "run_one", _stub_run),
    ):
        try:
            code = main(argv)
        except _Loaded:
            code = 0
    elapsed = time.perf_counter() - t0
    grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before) / 1024.0
    assert elapsed < 10.0, f"{argv}: {elapsed:.1f} s"
    assert grown_mb < 500.0, f"{argv}: peak memory grew by {grown_mb:.0f} MB"
    return code, out.getvalue(), err.getvalue()


def _check_outcome(code: int, err: str) -> None:
    assert "Traceback" not in err, err[-3000:]
    assert code in (0, 2), (code, err[-3000:])
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1, err[:3000]
        assert len(lines[0]) < 300, lines[0][:400]
        assert "internal error" not in lines[0], lines[0]


def _fuzz(files: tuple[bytes, bytes], argv: list[str], name: str) -> None:
    raw, csv = files
    with _workdir() as wd:
        (wd / name).write_bytes(raw)
        (wd / "pts.csv").write_bytes(csv)
        code, _out, err = _run(
            [*argv, str(wd / name)] if argv[0] == "check-config" else [*argv, str(wd / name), "--json"]
        )
    _check_outcome(code, err)


FUZZ = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large]
)


@FUZZ
@given(mutated(CONFIG_BASES))
def test_mutated_runtime_configs(files: tuple[bytes, bytes]) -> None:
    _fuzz(files, ["check-config"], "cfg.yaml")


@FUZZ
@given(mutated(SCENARIO_BASES))
def test_mutated_scenarios(files: tuple[bytes, bytes]) -> None:
    _fuzz(files, ["sim", "--scenario"], "s.yaml")


def test_the_unmutated_bases_pass() -> None:
    """The harness itself: the base documents are accepted (so a mutation is what gets refused)."""
    for bases, argv, name in (
        (CONFIG_BASES, ["check-config"], "cfg.yaml"),
        (SCENARIO_BASES, ["sim", "--scenario"], "s.yaml"),
    ):
        for data in bases:
            with _workdir() as wd:
                (wd / name).write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
                (wd / "pts.csv").write_text(CSV)
                code, _, err = _run([*argv, str(wd / name)])
            assert code == 0, err
