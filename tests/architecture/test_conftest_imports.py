"""A test module imports its folder's conftest only at its top: pytest imports every folder's
conftest.py under the one name ``conftest``, so a ``from conftest import`` inside a function, run
after another folder's conftest was loaded (tests/socketcan/ is collected after tests/runtime/),
gets that one instead."""

from __future__ import annotations

import ast

from arch_layout import ROOT


def test_conftest_is_imported_at_module_level_only() -> None:
    late = []
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        top = {id(n) for n in tree.body}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module == "conftest" and id(node) not in top:
                late.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert late == [], "import these at the module's top:\n" + "\n".join(late)
