"""Text taken from input files, made safe to print in an error message.

A corrupt or hostile file may hold any byte: terminal escapes (``ESC [ ...``), carriage returns,
invalid UTF-8. Whatever an error message quotes from a file, or from a parser's exception about
one (foamlib, VTK and plyfile quote the bytes they choke on), goes through ``printable`` first, so
that the terminal only ever shows plain characters and one message stays one short line.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import PurePath

#: Most characters of file content quoted in one message (the ellipsis included).
QUOTE_LIMIT = 80
#: Marks quoted text that was cut.
ELLIPSIS = "…"


def _escaped(ch: str) -> str:
    """One character as it prints: itself when printable, else its ``repr`` escape (``\\x1b``)."""
    return ch if ch.isprintable() else repr(ch)[1:-1]


def printable(value: object, limit: int = QUOTE_LIMIT) -> str:
    """``value`` as one line of plain characters, at most ``limit`` long.

    Args:
        value: Bytes (decoded as UTF-8; invalid bytes become ``\\xNN``), a string, or anything
            else (its ``str``), e.g. an exception from a parser.
        limit: Most characters of the result; longer text is cut and ends with ``ELLIPSIS``.

    Returns:
        The text with every non-printable character (control characters, ESC, newlines, tabs,
        bidirectional overrides) written as its Python escape, so a terminal shows it verbatim.
    """
    if isinstance(value, bytes | bytearray | memoryview):
        text = bytes(value).decode("utf-8", errors="backslashreplace")
    else:
        text = str(value)
    out: list[str] = []
    used = 0
    for ch in text:
        piece = _escaped(ch)
        if used + len(piece) > limit:
            # cut whole escapes only, leaving room for the ellipsis
            while out and used + len(ELLIPSIS) > limit:
                used -= len(out.pop())
            return "".join(out) + ELLIPSIS
        out.append(piece)
        used += len(piece)
    return "".join(out)


def printable_names(names: Iterable[object], sep: str = ", ") -> str:
    """Names read from a file (field names, ...), each ``printable``, joined by ``sep``."""
    return sep.join(printable(n) for n in names)


def is_outside(entry: str) -> bool:
    """Whether a file named by a series file lies outside that file's folder.

    Args:
        entry: The name as the series file writes it, relative to the series file's folder.

    Returns:
        True for an absolute path and for one that climbs out with ``..`` (judged on the text,
        as written: links inside the folder are the user's own choice and are followed).
    """
    if PurePath(entry).is_absolute() or os.path.isabs(entry):
        return True
    parts = PurePath(os.path.normpath(entry)).parts
    return bool(parts) and parts[0] == os.pardir
