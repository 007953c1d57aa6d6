"""Installed, the project is one package, ``wmr``: nothing else reaches site-packages.

Run from a directory outside the checkout, in the installed environment (the checkout's folders are
then not on sys.path), as a user's program would see it.
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from arch_layout import FOLDERS, ROOT


def _python(code: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=60, check=False
    )


def test_outside_the_checkout_wmr_imports_and_the_bare_names_are_not_ours(tmp_path: Path) -> None:
    ok = _python("import wmr, wmr.control.asmc, wmr.drivers.registry, wmr.runtime.loop.runtime", tmp_path)
    assert ok.returncode == 0, ok.stderr
    for name in FOLDERS:
        r = _python(
            "import importlib.util, sys\n"
            f"spec = importlib.util.find_spec({name!r})\n"
            "sys.exit(0 if spec is None else 3)",
            tmp_path,
        )
        assert r.returncode == 0, f"`import {name}` finds something outside the checkout: {r.stderr}"
    r = _python("import control", tmp_path)
    assert r.returncode != 0 and "No module named 'control'" in r.stderr


def test_python_dash_m_wmr_is_the_wmr_command(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "wmr", "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    assert "usage: wmr" in r.stdout and "run" in r.stdout and "replay" in r.stdout


def test_every_package_folder_is_listed_in_pyproject() -> None:
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    listed = set(meta["tool"]["setuptools"]["packages"])
    found = {"wmr"}
    for folder, name in FOLDERS.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            found.add(".".join([name, *rel.parts]))
    assert listed == found
    assert meta["tool"]["setuptools"]["package-dir"] == {"wmr": "wmr", **{v: k for k, v in FOLDERS.items()}}
    assert meta["project"]["license"] == "Apache-2.0" and meta["project"]["license-files"] == ["LICENSE"]
    assert (ROOT / "LICENSE").read_text(encoding="utf-8").lstrip().startswith("Apache License")
    assert (ROOT / "wmr" / "py.typed").exists()


@pytest.mark.slow
def test_the_wheel_holds_wmr_only_with_its_data_and_builds_without_deprecation_warnings(
    tmp_path: Path,
) -> None:
    """A real build (pip, isolated, from the package registry): what a robot installs."""
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-cache-dir", "-w", str(tmp_path), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    if r.returncode != 0 and ("Could not find a version" in r.stderr or "NewConnectionError" in r.stderr):
        pytest.skip(f"no package registry to build from: {r.stderr.strip().splitlines()[-1]}")
    assert r.returncode == 0, r.stderr
    log = r.stdout + r.stderr
    assert "Deprecat" not in log and "deprecat" not in log, log
    (wheel,) = tmp_path.glob("wmr_runtime-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"wmr"}, tops
    for wanted in ("wmr/py.typed", "wmr/__main__.py", "wmr/configs/sim.yaml", "wmr/configs/sensors.dbc"):
        assert wanted in names, wanted
    assert any(n.startswith("wmr/configs/scenarios/") and n.endswith(".yaml") for n in names)
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names), [
        n for n in names if "dist-info" in n
    ]
