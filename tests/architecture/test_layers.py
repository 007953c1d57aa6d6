"""The house rules, read from the code's own imports (static: nothing imported to check it).

- control/ is pure: it imports only itself, numpy and the standard library;
- drivers/ never imports runtime/;
- the loop (runtime/loop/) never imports the simulated world (drivers/sim/): it is handed its
  devices and the simulated plant through its ports;
- no import circle among the project's modules;
- no module over 600 lines.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

from arch_layout import FOLDERS, ROOT

STDLIB = set(sys.stdlib_module_names)


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join([FOLDERS[parts[0]], *parts[1:]])


def _modules() -> dict[str, Path]:
    out: dict[str, Path] = {}
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            out[_module_name(path)] = path
    return out


def _imports(path: Path, name: str) -> set[str]:
    """Every module named by an import statement, anywhere in the file (lazy imports too)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module or ""
            found.add(mod)
            found.update(f"{mod}.{a.name}" for a in node.names)  # `from pkg import module`
    return found


MODULES = _modules()
IMPORTS = {name: _imports(path, name) for name, path in MODULES.items()}


def _top(mod: str) -> str:
    return mod.split(".")[0]


def test_control_imports_only_itself_numpy_and_the_standard_library() -> None:
    bad = {
        name: sorted(m for m in mods if not (m.startswith("wmr.control") or _top(m) in STDLIB | {"numpy"}))
        for name, mods in IMPORTS.items()
        if name.startswith("wmr.control")
    }
    assert not {k: v for k, v in bad.items() if v}, bad


def test_drivers_never_import_runtime() -> None:
    bad = {
        name: sorted(m for m in mods if m.startswith("wmr.runtime") or _top(m) == "runtime")
        for name, mods in IMPORTS.items()
        if name.startswith("wmr.drivers")
    }
    assert not {k: v for k, v in bad.items() if v}, bad


def test_the_loop_never_imports_the_simulated_world() -> None:
    bad = {
        name: sorted(m for m in mods if m.startswith("wmr.drivers.sim"))
        for name, mods in IMPORTS.items()
        if name.startswith("wmr.runtime.loop")
    }
    assert not {k: v for k, v in bad.items() if v}, bad


def test_nothing_imports_the_old_top_level_names() -> None:
    """Installed, the code lives under wmr only: ``import control`` would be python-control's."""
    bad = {name: sorted(m for m in mods if _top(m) in FOLDERS) for name, mods in IMPORTS.items()}
    assert not {k: v for k, v in bad.items() if v}, bad


def _project_edges() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for name, mods in IMPORTS.items():
        edges[name] = {m for m in mods if m in MODULES and m != name}
    return edges


def test_no_import_circle() -> None:
    """Module-level imports and lazy ones alike: a circle is a knot whichever way it is tied.
    Importing a package's module also runs the package's __init__, which is left out here (ours
    hold no imports of their children)."""
    edges = _project_edges()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []
    counter = [0]

    def strongconnect(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                circles.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in edges:
        if v not in index:
            strongconnect(v)
    assert circles == [], circles


def test_no_module_over_600_lines() -> None:
    long = {
        str(path.relative_to(ROOT)): n
        for path in [*MODULES.values(), *(ROOT / "bench").glob("*.py")]
        if (n := len(path.read_text(encoding="utf-8").splitlines())) > 600
    }
    assert long == {}, long


def test_the_checker_sees_a_violation() -> None:
    """The rules are not vacuous: the loop does import the drivers' interfaces, control imports numpy."""
    assert any(m.startswith("wmr.drivers.interfaces") for m in IMPORTS["wmr.runtime.loop.runtime"])
    assert "numpy" in IMPORTS["wmr.control.batch_plant"]
    assert len(MODULES) > 100
