"""docs/foxglove-layout.json is the generated layout, its panels name channels and scalars that exist,
and docs/foxglove.md lists every topic and every scalars group."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from wmr.runtime.foxglove.layout import layout_json
from wmr.runtime.foxglove.messages import TOPICS
from wmr.runtime.foxglove.scalars import SCALARS_SCHEMA

ROOT = Path(__file__).resolve().parents[3]
LAYOUT = ROOT / "docs" / "foxglove-layout.json"
DOC = ROOT / "docs" / "foxglove.md"


def strings(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, dict):
        return [s for k, v in node.items() for s in (*strings(k), *strings(v))]
    if isinstance(node, list):
        return [s for v in node for s in strings(v)]
    return []


def test_the_docs_layout_is_the_generated_one() -> None:
    assert LAYOUT.read_text(encoding="utf-8") == layout_json("sim"), (
        "regenerate: python -m wmr.runtime.foxglove.layout sim > docs/foxglove-layout.json"
    )


def test_the_layout_names_channels_and_scalars_that_exist() -> None:
    names = [s for s in strings(json.loads(LAYOUT.read_text(encoding="utf-8"))) if s.startswith("/sim/")]
    assert names
    props = SCALARS_SCHEMA["properties"]
    for name in names:
        topic, _, path = name.partition(".")
        assert topic.removeprefix("/sim/") in TOPICS, name
        if path:
            group, _, field = path.partition(".")
            assert field in props[group]["properties"], name
    used = {n.partition(".")[0] for n in names}
    assert {"/sim/pose", "/sim/path", "/sim/scene", "/sim/scalars"} <= used
    panels = re.findall(r'"panelType": "(\w+)"', LAYOUT.read_text(encoding="utf-8"))
    assert {"ThreeDee", "Plot", "Indicator", "StateTransitions"} <= set(panels)


def test_the_doc_lists_every_topic_and_scalars_group() -> None:
    text = DOC.read_text(encoding="utf-8")
    for name in TOPICS:
        assert f"`/R/{name}`" in text, name
    for group in SCALARS_SCHEMA["properties"]:
        if group not in ("t_s", "tick"):
            assert f"| `{group}` |" in text, group
