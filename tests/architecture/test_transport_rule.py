"""The drivers do not branch on the bus they run on: the same driver code on python-can's virtual bus
and on SocketCAN. What the real stack needs (kernel filters, error frames, the receive buffer) is
decided in one place, drivers/can_socket.py (with drivers/transport.py, which opens the bus)."""

from __future__ import annotations

import ast
from pathlib import Path

from arch_layout import ROOT

TRANSPORT = {ROOT / "drivers" / "can_socket.py", ROOT / "drivers" / "transport.py"}


def _names(node: ast.expr) -> set[str]:
    if isinstance(node, ast.Attribute):
        return {node.attr}
    if isinstance(node, ast.Name):
        return {node.id}
    return set()


def _interface_branches(path: Path) -> list[str]:
    """Comparisons of an ``interface`` (a name or an attribute) with anything: the branch forbidden."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            if any("interface" in _names(side) for side in sides):
                found.append(f"{path.name}:{node.lineno}: {ast.unparse(node)}")
    return found


def test_no_driver_compares_its_interface() -> None:
    drivers = [p for p in sorted((ROOT / "drivers").rglob("*.py")) if p not in TRANSPORT]
    assert drivers
    offenders = [hit for path in drivers for hit in _interface_branches(path)]
    assert offenders == [], "a driver branches on the CAN interface's name:\n" + "\n".join(offenders)


def test_the_rule_sees_a_branch(tmp_path: Path) -> None:
    sample = ROOT / "drivers" / "cia402" / "driver.py"
    text = sample.read_text(encoding="utf-8") + '\n\nif settings.interface == "socketcan":\n    pass\n'
    probe = tmp_path / "probe.py"
    probe.write_text(text, encoding="utf-8")
    assert [h for h in _interface_branches(probe) if "socketcan" in h] == [
        f"probe.py:{text.count(chr(10)) - 1}: settings.interface == 'socketcan'"
    ]
