"""Text helpers the drivers share for their one-line error messages."""

from __future__ import annotations


def one_line(value) -> str:
    """``value`` (an exception or any text) on one line, runs of whitespace collapsed; an exception
    with no text gives its type's name, so a message never ends in an empty ``()``."""
    text = " ".join(str(value).split())
    if not text and isinstance(value, BaseException):
        return type(value).__name__
    return text
