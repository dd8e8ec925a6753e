"""The one text reader (hecal.fileio): bounded pieces, a size limit, one message for non-UTF-8 files,
and the output guard that keeps a command from writing over its input or an existing file."""

from __future__ import annotations

import os
import threading

import pytest

from hecal.errors import BadInputFileError
from hecal.fileio import MAX_TEXT_BYTES, check_output_path, parse_json, read_json_file, read_text_file

NOT_TEXT = "is not a UTF-8 text file (binary, or UTF-16): give a thing, saved as UTF-8"


def error_of(path, **kwargs) -> str:
    with pytest.raises(BadInputFileError) as info:
        read_text_file(path, "a thing", "fill it", **kwargs)
    text = str(info.value)
    assert "\n" not in text and info.value.exit_code == 2
    return text


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-16-be", "utf-32"])
def test_utf16_and_utf32_text_is_refused_with_one_message(tmp_path, encoding):
    path = tmp_path / "spec.yaml"
    path.write_bytes("type: charuco\ncolumns: 5\n".encode(encoding))  # with and without a BOM
    assert error_of(path) == f"{path} {NOT_TEXT}"


def test_binary_is_refused_with_the_same_message(tmp_path):
    path = tmp_path / "photo.yaml"
    path.write_bytes(bytes(range(256)) * 4)
    assert error_of(path) == f"{path} {NOT_TEXT}"


def test_utf8_with_and_without_bom_and_text_across_pieces(tmp_path):
    path = tmp_path / "t.txt"
    text = "é" * (2**20 + 1)  # 2 bytes a character: a piece boundary falls inside one
    path.write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    assert read_text_file(path, "a thing", "fill it") == text


def test_a_huge_regular_file_is_refused_from_its_size(tmp_path):
    path = tmp_path / "huge.csv"
    with open(path, "wb") as f:  # sparse: takes no disk space, and reading it would take 200 MB of memory
        f.truncate(200 * 2**20)
    assert error_of(path) == f"{path} is larger than {MAX_TEXT_BYTES / 2**20:g} MiB, more than a thing ever " \
                             "holds: give a thing"


def _fifo_feeding(tmp_path, piece: bytes, total: int):
    """A FIFO in ``tmp_path`` and the thread that writes ``piece`` into it until ``total`` bytes or the
    reader leaves (a stream of known length: a reader without a limit ends too, and the test fails)."""
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)

    def write():
        try:
            with open(fifo, "wb") as out:
                for _ in range(total // len(piece)):
                    out.write(piece)
        except BrokenPipeError:
            pass

    writer = threading.Thread(target=write, daemon=True)
    writer.start()
    return fifo, writer


def test_a_stream_of_nul_bytes_is_refused_at_its_first_piece(tmp_path):
    fifo, writer = _fifo_feeding(tmp_path, bytes(2**16), 8 * 2**20)
    assert error_of(fifo) == f"{fifo} {NOT_TEXT}"
    writer.join(timeout=30)
    assert not writer.is_alive()


def test_a_stream_of_text_stops_at_the_size_limit(tmp_path):
    fifo, writer = _fifo_feeding(tmp_path, b"a,b,c\n" * 1000, 8 * 2**20)
    assert "is larger than 0.0625 MiB" in error_of(fifo, max_bytes=2**16)
    writer.join(timeout=30)
    assert not writer.is_alive()


def test_json_reading_has_one_line_errors(tmp_path):
    path = tmp_path / "r.json"
    path.write_text('{"a": [1, 2]}', encoding="utf-8")
    assert read_json_file(path, "a thing", "fill it") == {"a": [1, 2]}
    with pytest.raises(BadInputFileError, match=r"^src, line 2: not valid JSON \(.+\): fix it$"):
        parse_json('{"a":\n ]', "src", ": fix it")
    with pytest.raises(BadInputFileError, match="nested too deeply"):
        parse_json("[" * 100000, "src")
    path.write_bytes("{}".encode("utf-16"))
    with pytest.raises(BadInputFileError, match="not a UTF-8 text file"):
        read_json_file(path, "a thing", "fill it")


def test_an_output_is_never_an_input_and_needs_force_to_replace_a_file(tmp_path):
    given = tmp_path / "poses.csv"
    given.write_text("x\n", encoding="utf-8")
    with pytest.raises(BadInputFileError, match="poses.csv is an input of this command: write the output to another"):
        check_output_path(given, force=True, inputs=[given])
    with pytest.raises(BadInputFileError, match="is an input"):  # the same file under another name
        check_output_path(tmp_path / "." / "poses.csv", force=True, inputs=[None, given])
    with pytest.raises(BadInputFileError, match="poses.csv exists: pick another name or pass --force to overwrite"):
        check_output_path(given)
    assert check_output_path(given, force=True) == given
    assert check_output_path(tmp_path / "new.json", inputs=[given]) == tmp_path / "new.json"
    with pytest.raises(BadInputFileError, match="is a directory"):
        check_output_path(tmp_path, force=True)
    assert given.read_text(encoding="utf-8") == "x\n"


def test_an_output_under_another_name_or_inside_an_input_folder_is_refused(tmp_path):
    given = tmp_path / "poses.csv"
    given.write_text("x\n", encoding="utf-8")
    (tmp_path / "link.csv").symlink_to(given)
    os.link(given, tmp_path / "hard.csv")
    (tmp_path / "sub").mkdir()
    for other in (tmp_path / "link.csv", tmp_path / "hard.csv", tmp_path / "sub" / ".." / "poses.csv"):
        with pytest.raises(BadInputFileError, match=f"^{other} is an input of this command"):
            check_output_path(other, force=True, inputs=[given])
    folder = tmp_path / "session"
    (folder / "frames").mkdir(parents=True)
    (tmp_path / "into").symlink_to(folder)
    for inside in (folder / "stations.jsonl", folder / "frames" / "x.png", tmp_path / "into" / "new.json"):
        with pytest.raises(BadInputFileError, match=f"^{inside} is inside {folder}, a folder this command reads: "
                                                    "write the output outside that folder$"):
            check_output_path(inside, force=True, inputs=[folder])
    with pytest.raises(BadInputFileError, match="is an input"):
        check_output_path(tmp_path / "into", force=True, inputs=[folder])
    assert check_output_path(tmp_path / "session.json", inputs=[folder]) == tmp_path / "session.json"
    dangling = tmp_path / "dangling.json"
    dangling.symlink_to(tmp_path / "nowhere.json")  # a link to nothing is a file there: not followed
    with pytest.raises(BadInputFileError, match="dangling.json exists: write it elsewhere or pass -f to overwrite"):
        check_output_path(dangling, option="-f", elsewhere="write it elsewhere")
    assert check_output_path(dangling, force=True) == dangling
