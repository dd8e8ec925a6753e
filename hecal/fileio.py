"""Small pieces every file-handling module shares: reading a text or YAML file, plain-JSON values.

Reading errors are one line naming the file. A YAML syntax error always reads
``FILE, line N: not valid YAML (PROBLEM)`` (:func:`parse_yaml`), like a JSON one
(``FILE, line N: not valid JSON (PROBLEM)``, :func:`parse_json`); :func:`read_yaml_file` and
:func:`read_json_file` read and parse a file. Every text file people hand in is read by
:func:`read_text_file`: in bounded pieces, with a size limit, and one message for a file that is not
UTF-8 text. :func:`check_output_path` keeps a command from writing over its input, into an input folder or over
an existing file.
"""

from __future__ import annotations

import codecs
import json
import math
import os
import stat
from pathlib import Path, PurePath

import numpy as np
import yaml

from hecal.errors import BadInputError, BadInputFileError

#: The largest text file hecal reads (bytes). A pose CSV of 100 000 stations (about 20 MB) fits; anything
#: bigger is not a file a person handed in, and is refused before it is read.
MAX_TEXT_BYTES = 64 * 2**20
#: Text is read and decoded in pieces of this many bytes, so a bad file is refused at its first piece.
_CHUNK_BYTES = 2**20
_UTF16_BOMS = (b"\xff\xfe", b"\xfe\xff")


def read_text_file(path: Path, kind: str, empty_hint: str, missing: str | None = None,
                   max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The text of ``path`` (UTF-8, BOM allowed), or a one-line error naming it.

    ``kind`` says what the file should be ("a pose file"); ``empty_hint`` what to do when it is empty;
    ``missing``, if given, names the file when it does not exist (``FILE: MISSING not found``).
    The file is read in pieces of at most 1 MiB and refused at the first piece that is not UTF-8
    text (binary, UTF-16: one message for all) or once it passes ``max_bytes``; a regular file
    larger than that is refused from its size, before anything is read (``/dev/zero``, a FIFO and
    a huge file all stop early).
    """
    path = Path(path)
    not_text = f"{path} is not a UTF-8 text file (binary, or UTF-16): give {kind}, saved as UTF-8"
    too_big = f"{path} is larger than {max_bytes / 2**20:g} MiB, more than {kind} ever holds: give {kind}"
    try:
        with path.open("rb") as stream:
            if stat.S_ISREG(os.fstat(stream.fileno()).st_mode) and os.fstat(stream.fileno()).st_size > max_bytes:
                raise BadInputFileError(too_big)
            decoder = codecs.getincrementaldecoder("utf-8-sig")()
            pieces, size = [], 0
            while chunk := stream.read(_CHUNK_BYTES):
                if (size == 0 and chunk.startswith(_UTF16_BOMS)) or b"\0" in chunk:
                    raise BadInputFileError(not_text)  # NUL: binary, or UTF-16 without its BOM
                size += len(chunk)
                if size > max_bytes:
                    raise BadInputFileError(too_big)
                pieces.append(decoder.decode(chunk))
            pieces.append(decoder.decode(b"", final=True))
    except UnicodeDecodeError:
        raise BadInputFileError(not_text) from None
    except OSError as exc:
        if missing is not None and isinstance(exc, FileNotFoundError):
            raise BadInputFileError(f"{path}: {missing} not found") from None
        raise BadInputFileError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    text = "".join(pieces)
    if not text.strip():
        raise BadInputFileError(f"{path} is empty: {empty_hint}")
    return text


def parse_json(text: str, source, advice: str = ""):
    """``json.loads(text)``; a syntax error is one line naming ``source`` and the line (+ ``advice``):
    ``SOURCE, line N: not valid JSON (PROBLEM)ADVICE``."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise BadInputFileError(f"{source}, line {exc.lineno}: not valid JSON ({exc.msg}){advice}") from None
    except RecursionError:
        raise BadInputFileError(f"{source}: not valid JSON (nested too deeply){advice}") from None


def read_json_file(path: Path, kind: str, empty_hint: str, missing: str | None = None, advice: str = ""):
    """The parsed contents of the JSON file ``path``: :func:`read_text_file` (same arguments), then
    :func:`parse_json` (+ ``advice``)."""
    return parse_json(read_text_file(path, kind, empty_hint, missing), path, advice)


def check_output_path(path, force: bool = False, inputs=(), option: str = "--force",
                      elsewhere: str = "pick another name") -> Path:
    """``path`` as a :class:`Path`, once it is safe to write: the one rule every command that writes a
    file follows, checked before the command does its work.

    Refuses, each in one line that says what to do:

    * one of ``inputs`` (the files and folders the command reads), ``force`` or not: compared as
      resolved paths and as files, so ``./X``, ``../dir/X``, a link to X and a hard link of X are X;
    * a path inside an input folder (a session folder, a folder of pose files or of images), ``force``
      or not: a session folder holds only what hecal records there;
    * a folder;
    * a path that exists (a link too, even one to nothing) unless ``force``: ``FILE exists: ELSEWHERE
      or pass OPTION to overwrite it``.
    """
    path = Path(path)
    resolved = path.resolve()
    for given in inputs:
        if given is None:
            continue
        given = Path(given)
        if not given.exists():
            continue
        if resolved == given.resolve() or (path.exists() and os.path.samefile(path, given)):
            raise BadInputFileError(f"{path} is an input of this command: write the output to another file")
        if given.is_dir() and resolved.is_relative_to(given.resolve()):
            raise BadInputFileError(f"{path} is inside {given}, a folder this command reads: write the output "
                                    "outside that folder")
    if path.is_dir():
        raise BadInputFileError(f"{path} is a directory: give a file name to write")
    if os.path.lexists(path) and not force:
        raise BadInputFileError(f"{path} exists: {elsewhere} or pass {option} to overwrite it")
    return path


def jsonable(value, strict: bool = False):
    """``value`` with numpy arrays and scalars, tuples and paths turned into plain JSON types.

    Non-finite floats become ``None`` (JSON has no NaN); dict keys become strings. With
    ``strict``, anything else that is not a string or None is an error instead of passed through.
    """
    if isinstance(value, dict):
        return {str(k): jsonable(v, strict) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v, strict) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist(), strict)
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, PurePath):
        return value.as_posix()
    if strict and not (value is None or isinstance(value, str)):
        raise BadInputError(f"cannot store a {type(value).__name__}: give numbers, strings, lists or dicts")
    return value


def opencv_message(exc: BaseException) -> str:
    """The useful part of an OpenCV error, on one line."""
    cause = exc.__cause__ or exc
    text = " ".join(str(cause).split())
    return text.split("error: ", 1)[-1] if "error: " in text else text


def open_filestorage(path: Path, layout: str):
    """``cv2.FileStorage`` opened for reading, or a one-line error saying what ``layout`` was expected."""
    import cv2

    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        raise BadInputFileError(f"{path}: not a readable OpenCV FileStorage file ({opencv_message(exc)})") from None
    if not storage.isOpened():
        storage.release()
        raise BadInputFileError(f"{path}: OpenCV could not open it as FileStorage: {layout}")
    return storage


def read_yaml_file(path: Path, kind: str, empty_hint: str, missing: str | None = None, advice: str = ""):
    """The parsed contents of the YAML file ``path``: :func:`read_text_file` (same arguments), then
    :func:`parse_yaml` (+ ``advice``). A file with no YAML document (only comments) is empty too."""
    data = parse_yaml(read_text_file(path, kind, empty_hint, missing), path, advice)
    if data is None:
        raise BadInputFileError(f"{path} is empty: {empty_hint}")
    return data


def parse_yaml(text: str, source, advice: str = ""):
    """``yaml.safe_load(text)``; a syntax error is one line naming ``source`` and the line (+ ``advice``):
    ``SOURCE, line N: not valid YAML (PROBLEM)ADVICE``."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f", line {mark.line + 1}" if mark is not None else ""
        problem = " ".join(str(getattr(exc, "problem", None) or "syntax error").split())
        raise BadInputFileError(f"{source}{line}: not valid YAML ({problem}){advice}") from None
