"""``wmr sim ... --plot DIR`` for every kind of run (pure, --loop, event scenarios, --paper, --controller
all): DIR is made, the PNGs listed are the ones written, and nothing else is claimed."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from wmr.runtime.cli.main import main

pytest.importorskip("matplotlib")

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PANELS = (
    "a-trajectory",
    "b-position-error",
    "c-linear-velocity",
    "d-angular-velocity",
    "e-velocity-error",
    "f-torque",
)

SHORT_SLIP = """\
name: short-icy
duration_s: 1.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 1.0, vy_mps: 0.0}
slip: {kind: step, t1_s: 0.3, t2_s: 0.6, u_mps: 0.1, theta_r_radps: 2.0, theta_l_radps: 1.0, ramp_s: 0.1}
initial: reference
controller:
  kind: eso-asmc
  asmc: {switching: tanh, boundary_layer: 0.05}
"""
SHORT_EVENT = """\
name: short-touch
duration_s: 1.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
controller:
  kind: eso-asmc
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: touch, at_s: 0.4, duration_s: 0.2}
"""


def _figures(name: str, disturbance: bool = True) -> set[str]:
    out = {f"{name}.png"} | {f"{name}-{p}.png" for p in PANELS}
    return out | ({f"{name}-disturbance.png"} if disturbance else set())


def _listed(text: str, out_dir: Path) -> list[str]:
    """The files a `wmr sim --plot` output lists, after its 'N figures written to DIR/:' line."""
    lines = text.splitlines()
    head = [i for i, line in enumerate(lines) if line.endswith(f"figures written to {out_dir}/:")]
    assert len(head) == 1, text
    n = int(lines[head[0]].split()[0])
    names = [line.strip() for line in lines[head[0] + 1 : head[0] + 1 + n]]
    assert all(line.startswith("  ") for line in lines[head[0] + 1 : head[0] + 1 + n])
    return names


def _check_written(listed: list[str], out_dir: Path, expected: set[str]) -> None:
    assert out_dir.is_dir()
    assert set(listed) == expected and len(listed) == len(expected)
    assert {p.name for p in out_dir.iterdir()} == expected  # nothing unlisted, nothing missing
    for name in listed:
        data = (out_dir / name).read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 5_000, name


@pytest.fixture
def scenarios(tmp_path: Path) -> dict[str, Path]:
    out = {}
    for name, text in (("short-icy", SHORT_SLIP), ("short-touch", SHORT_EVENT)):
        path = tmp_path / f"{name}.yaml"
        path.write_text(text)
        out[name] = path
    return out


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--scenario", "{short-icy}"], _figures("short-icy")),  # pure
        (["--scenario", "{short-icy}", "--loop"], _figures("short-icy")),
        (["--scenario", "{short-touch}"], _figures("short-touch")),  # events: always the loop
        (
            ["--scenario", "{short-icy}", "--controller", "all"],
            _figures("short-icy"),
        ),  # one figure, 2 ESO columns
        (["--scenario", "{short-icy}", "--controller", "pi"], _figures("short-icy", disturbance=False)),
        (["--paper", "--controller", "eso-asmc"], _figures("paper-line") | _figures("paper-circle")),
    ],
    ids=["pure", "loop", "events", "all", "no-eso", "paper"],
)
def test_plot_writes_what_it_lists(
    args: list[str],
    expected: set[str],
    scenarios: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out_dir = tmp_path / "not" / "yet" / "there"
    argv = [a.format(**{k: str(v) for k, v in scenarios.items()}) if a.startswith("{") else a for a in args]
    assert main(["sim", *argv, "--plot", str(out_dir)]) == 0
    out = capsys.readouterr().out
    _check_written(_listed(out, out_dir), out_dir, expected)


def test_event_obstacle_in_a_process(tmp_path: Path) -> None:
    """The shipped event scenario of the report (it used to print "figures written" and write nothing),
    in a real process; with --json, stdout stays one JSON object and the list goes to stderr."""
    out_dir = tmp_path / "figs"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "wmr",
            "sim",
            "--scenario",
            "event-obstacle",
            "--json",
            "--plot",
            str(out_dir),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout)["scenario"] == "event-obstacle"
    _check_written(_listed(proc.stderr, out_dir), out_dir, _figures("event-obstacle"))
