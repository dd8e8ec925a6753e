"""Small pieces every file-handling module shares: reading a text or YAML file, plain-JSON values.

Reading errors are one line naming the file. A YAML syntax error always reads
``FILE, line N: not valid YAML (PROBLEM)`` (:func:`parse_yaml`), like a JSON one
(``FILE, line N: not valid JSON (PROBLEM)``); :func:`read_yaml_file` reads and parses a file.
"""

from __future__ import annotations

import math
from pathlib import Path, PurePath

import numpy as np
import yaml

from hecal.errors import BadInputError, BadInputFileError


def read_text_file(path: Path, kind: str, empty_hint: str, missing: str | None = None) -> str:
    """The text of ``path`` (UTF-8, BOM allowed), or a one-line error naming it.

    ``kind`` says what the file should be ("a pose file"); ``empty_hint`` what to do when it is empty;
    ``missing``, if given, names the file when it does not exist (``FILE: MISSING not found``).
    """
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise BadInputFileError(f"{path} is not a UTF-8 text file: give {kind}") from None
    except OSError as exc:
        if missing is not None and isinstance(exc, FileNotFoundError):
            raise BadInputFileError(f"{path}: {missing} not found") from None
        raise BadInputFileError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    if not text.strip():
        raise BadInputFileError(f"{path} is empty: {empty_hint}")
    return text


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
