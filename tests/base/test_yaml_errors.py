"""One YAML reader (hecal.fileio): every YAML file hecal reads reports a syntax error the same way."""

from __future__ import annotations

import re

import pytest

from hecal.cell.pantilt import load_axes
from hecal.cell.world import load_world
from hecal.errors import BadInputFileError
from hecal.fileio import parse_yaml, read_yaml_file
from hecal.planning.plans import load_plan
from hecal.vision.intrinsics import load_intrinsics
from hecal.vision.targets import TargetSpec

READERS = {"world": load_world, "target": TargetSpec.load, "plan": load_plan, "pan-tilt model": load_axes,
           "intrinsics": load_intrinsics}


def message(reader, path) -> str:
    with pytest.raises(BadInputFileError) as info:
        reader(path)
    text = str(info.value)
    assert "\n" not in text and info.value.exit_code == 2
    return text


@pytest.mark.parametrize("name", sorted(READERS))
def test_a_syntax_error_names_the_file_and_the_line(tmp_path, name):
    path = tmp_path / "broken.yaml"
    path.write_text("schema_version: 1\ncamera_matrix: [1, 2\n  - ]: {\n", encoding="utf-8")
    text = message(READERS[name], path)
    assert re.fullmatch(rf"{re.escape(str(path))}, line \d+: not valid YAML \(.+\)", text), text


@pytest.mark.parametrize("name", ["world", "target", "plan", "pan-tilt model"])
def test_empty_and_unreadable_files(tmp_path, name):
    reader = READERS[name]
    (tmp_path / "comments.yaml").write_text("# nothing here\n", encoding="utf-8")
    assert message(reader, tmp_path / "comments.yaml").startswith(f"{tmp_path / 'comments.yaml'} is empty: ")
    (tmp_path / "binary.yaml").write_bytes(bytes(range(256)))
    assert "is not a UTF-8 text file" in message(reader, tmp_path / "binary.yaml")
    assert "cannot read it" in message(reader, tmp_path)  # a directory


def test_the_reader_itself(tmp_path):
    assert parse_yaml("a: 1\n", "x") == {"a": 1}
    with pytest.raises(BadInputFileError, match=r"^src, line 2: not valid YAML \(.+\): fix it$"):
        parse_yaml("a: [1\n", "src", ": fix it")
    path = tmp_path / "t.yaml"
    path.write_text("\ufeffa: [1, 2]\n", encoding="utf-8")  # a BOM is allowed
    assert read_yaml_file(path, "a thing (YAML)", "fill it") == {"a": [1, 2]}
    with pytest.raises(BadInputFileError, match="t2.yaml: thing not found$"):
        read_yaml_file(tmp_path / "t2.yaml", "a thing (YAML)", "fill it", missing="thing")
    with pytest.raises(BadInputFileError, match=r"t2.yaml: cannot read it \("):
        read_yaml_file(tmp_path / "t2.yaml", "a thing (YAML)", "fill it")
