"""`wmr cmd ROBOT path FILE`: CSV, YAML and JSON path files as the cmd/path message; bad files exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from wmr.runtime.cli.main import main
from wmr.runtime.cli.path_file import PathFileError, path_message


def test_csv_with_a_header_and_speeds(tmp_path: Path) -> None:
    f = tmp_path / "square.csv"
    f.write_text("x,y,v\n# a comment\n0,0,0.2\n1,0,0.3\n1,1,0.3\n")
    msg = json.loads(path_message(f))
    assert msg == {
        "points": [[0, 0], [1, 0], [1, 1]],
        "speeds": [0.2, 0.3, 0.3],
        "path_id": "square",
        "frame": "map",
    }


def test_yaml_list_and_json_mapping(tmp_path: Path) -> None:
    y = tmp_path / "p.yaml"
    y.write_text("- [0, 0]\n- [2, 1]\n")
    assert json.loads(path_message(y))["points"] == [[0, 0], [2, 1]]
    j = tmp_path / "p.json"
    j.write_text(json.dumps({"path_id": "mine", "poses": [[0, 0, 0], [1, 0, 0]]}))
    msg = json.loads(path_message(j))
    assert msg["path_id"] == "mine" and msg["poses"] == [[0, 0, 0], [1, 0, 0]]


@pytest.mark.parametrize(
    ("name", "text", "reason"),
    [
        ("bad.csv", "0,0\n1,x\n", "bad.csv:2: expected x,y or x,y,v"),
        ("mixed.csv", "0,0\n1,1,0.5\n", "mixed.csv:2: expected x,y or x,y,v on every line alike"),
        ("bad.json", "{", "bad.json: not valid JSON"),
        ("bad.yaml", "a: [1", "bad.yaml: not valid YAML"),
        ("scalar.yaml", "3", "expected a list of points"),
    ],
)
def test_a_bad_file_names_itself(tmp_path: Path, name: str, text: str, reason: str) -> None:
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(PathFileError, match=reason):
        path_message(f)


def test_wmr_cmd_path_with_a_missing_or_bad_file_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["cmd", "r1", "path", str(tmp_path / "none.csv"), "--connect", "tcp/127.0.0.1:1"]) == 2
    assert "none.csv" in capsys.readouterr().err
    assert main(["cmd", "r1", "path", "--connect", "tcp/127.0.0.1:1"]) == 2
    assert "usage: wmr cmd ROBOT path FILE" in capsys.readouterr().err
