"""One OpenFOAM file as foamlib reads it, with the checks foamlib does not make.

foamlib parses ASCII and binary files and decompresses ``.gz`` ones itself. It does not check
that a file is complete: a truncated ASCII list can take its parser minutes, and a list shorter
than its count comes back ragged. Both are refused here first, with the file named.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

from vfbubbles.core.frames import FrameError
from vfbubbles.io.readers.text import printable

#: Suffix of a file the solver wrote with ``writeCompression on``.
GZ = ".gz"
#: The header's format entry, ``format binary;`` (searched in the first bytes only).
_BINARY = re.compile(rb"format\s+binary")
#: The header's class entry, ``class volScalarField;``.
_CLASS = re.compile(rb"\bclass\s+(\w+)\s*;")
#: How far into a file its ``FoamFile`` header is looked for, bytes.
_HEADER_REACH = 2000
#: Comments: ``// ...`` to the end of the line, and ``/* ... */``.
_COMMENTS = re.compile(rb"//[^\n]*|/\*.*?\*/", re.S)
#: A field's list, ``nonuniform List<scalar> 1875 (``: type, count. (Searched from the literal
#: word: a pattern that starts with the keyword's ``\w+`` is tried at every digit of the data.)
_NONUNIFORM_LIST = re.compile(rb"nonuniform\s+List<(\w+)>\s*(\d+)\s*\(")
#: The keyword before a list (``internalField``, ``value``), at the end of the text before it.
_KEYWORD = re.compile(rb"(\w+)\s*$")
#: How far before ``nonuniform`` its keyword is looked for, bytes.
_KEYWORD_REACH = 200
#: The end of a list of vectors (or tensors): the last value's ``)`` and the list's.
_GROUPS_END = re.compile(rb"\)\s*\)")
#: The ``internalField`` keyword at the start of a line (the header and comments come before).
_INTERNAL_FIELD = re.compile(rb"^[ \t]*internalField\s+", re.M)
#: Bytes of one binary value of each field type (OpenFOAM's default 64-bit scalars).
_BINARY_SIZES = {"scalar": 8, "vector": 24, "symmTensor": 48, "tensor": 72,
                 "sphericalTensor": 8}  # fmt: skip


def _foam():
    try:
        import foamlib
    except ImportError:  # pragma: no cover - foamlib is a dependency
        raise ImportError("reading OpenFOAM cases needs foamlib: pip install foamlib") from None
    return foamlib


def existing(path: Path) -> Path | None:
    """``path`` or, where only that is written, ``path.gz``; None when neither is a file."""
    if path.is_file():
        return path
    gz = path.with_name(path.name + GZ)
    return gz if gz.is_file() else None


def file_bytes(path: Path) -> bytes:
    """The content of ``path`` as OpenFOAM reads it (a ``.gz`` file decompressed)."""
    data = path.read_bytes()
    if path.name.endswith(GZ):
        import gzip

        try:
            data = gzip.decompress(data)
        except (OSError, EOFError) as e:
            raise FrameError(f"{path}: not a readable gzip file ({printable(e)})") from None
    return data


def header_class(path: Path) -> str | None:
    """The ``class`` of the file's ``FoamFile`` header (``faceCompactList``), or None."""
    m = _CLASS.search(file_bytes(path)[:_HEADER_REACH])
    return m.group(1).decode("ascii", "replace") if m else None


def is_binary(path: Path) -> bool:
    """Whether the file's header says ``format binary`` (only the header is read)."""
    if path.name.endswith(GZ):
        import gzip

        try:
            with gzip.open(path) as f:
                head = f.read(_HEADER_REACH)
        except (OSError, EOFError) as e:
            raise FrameError(f"{path}: not a readable gzip file ({printable(e)})") from None
    else:
        with path.open("rb") as f:
            head = f.read(_HEADER_REACH)
    return bool(_BINARY.search(head))


def without_comments(data: bytes) -> bytes:
    """``data`` with its comments blanked; newlines are kept, so line numbers stay right."""
    return _COMMENTS.sub(lambda m: re.sub(rb"[^\n]", b" ", m.group()), data)


def parsed(path: Path, content: bytes | None = None) -> tuple[object, list[str]]:
    """The whole content of an OpenFOAM file as foamlib parses it, and foamlib's warnings.

    Args:
        path: The file (named in messages).
        content: Its bytes as they are to be parsed, where the caller changed them (default:
            the file's own).

    Returns:
        (content, warnings): ``FoamFile(path).as_dict()`` (a dict or foamlib's multi-dict, in
        the file's order, without the ``FoamFile`` header; the data of a file of only data, as
        ``points``, under the key None), and the messages foamlib warned while parsing (a
        keyword written twice: it keeps the last).

    Raises:
        FrameError: no such file, a truncated file, or one foamlib cannot parse.
    """
    foamlib = _foam()
    if not path.is_file():
        raise FrameError(f"{path}: no such file")
    check_complete(path, content)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if content is None:
                d = foamlib.FoamFile(path).as_dict()
            else:
                d = foamlib.FoamFile.loads(content)
    except Exception as e:  # foamlib raises its parser's exceptions on a corrupt file
        raise FrameError(f"{path}: cannot be parsed ({type(e).__name__}: {printable(e)})") from None
    return d, [str(w.message) for w in caught]


def entry(path: Path, key: str):
    """One top-level entry of a field or mesh file (``internalField``), errors named."""
    foamlib = _foam()
    if not path.is_file():
        raise FrameError(f"{path}: no such file")
    check_complete(path)
    try:
        return foamlib.FoamFile(path)[key]
    except KeyError:
        raise FrameError(f"{path}: has no entry {printable(key)!r}") from None
    except Exception as e:  # foamlib raises its parser's exceptions on a corrupt file
        raise FrameError(f"{path}: cannot be parsed ({type(e).__name__}: {printable(e)})") from None


def internal_field(path: Path):
    """The ``internalField`` of a field file, as foamlib parses it (a number, a tuple, an array).

    foamlib parses a whole file to give one entry, and takes most of a second over some
    boundary entries (the contact-angle lists of multiphaseInterFoam's ``alpha.*``); the cells
    need only ``internalField``. So its bytes are cut out (an ASCII list to its closing
    bracket, a binary one by its count and value size) and foamlib parses just them; a layout
    not recognised here is parsed whole.

    Raises:
        FrameError: no such file, a truncated or corrupt file.
    """
    if not path.is_file():
        raise FrameError(f"{path}: no such file")
    check_complete(path)
    content = file_bytes(path)
    snippet = _internal_field_bytes(path, content)
    if snippet is None:
        return entry(path, "internalField")
    try:
        return _foam().FoamFile.loads(snippet)["internalField"]
    except Exception as e:  # foamlib raises its parser's exceptions on a corrupt file
        raise FrameError(f"{path}: cannot be parsed ({type(e).__name__}: {printable(e)})") from None


def _internal_field_bytes(path: Path, content: bytes) -> bytes | None:
    """``internalField ...;`` cut out of a field file's bytes; None where not recognised."""
    key = _INTERNAL_FIELD.search(content)
    if key is None:
        return None
    rest = content[key.end() :]
    if rest.startswith(b"uniform"):
        end = content.find(b";", key.end())
        return content[key.start() : end + 1] if end > 0 else None
    head = _NONUNIFORM_LIST.match(rest)
    if head is None:
        return None
    kind, count = head.group(1).decode("ascii", "replace"), int(head.group(2))
    body = key.end() + head.end()
    if _BINARY.search(content[:_HEADER_REACH]):
        if kind not in _BINARY_SIZES:
            return None
        close = body + count * _BINARY_SIZES[kind]
        if close >= len(content):
            raise FrameError(f"{path}: truncated (internalField holds fewer than its {count} "
                             "binary values)")  # fmt: skip
        if content[close : close + 1] != b")":
            return None  # another value size (a scalar=32 build): foamlib reads it whole
        end = close + 1
    elif kind == "scalar":
        end = content.find(b")", body) + 1
    else:
        m = _GROUPS_END.search(content, body)
        end = m.end() if m else 0
    semicolon = content.find(b";", end)
    return content[key.start() : semicolon + 1] if end > 0 and semicolon > 0 else None


def data(path: Path):
    """The data of a file that is only data (``points``, ``faces``, ``cellProcAddressing``)."""
    content, _ = parsed(path)
    if None not in content:
        raise FrameError(f"{path}: holds no data list")
    return content[None]


def check_complete(path: Path, data: bytes | None = None) -> None:
    """Refuse a truncated ASCII file before parsing it: foamlib's parser can take minutes on one.

    A complete file has balanced brackets; binary files are not checked (their data may hold
    any byte).

    Args:
        path: The file (``.gz`` files are checked decompressed).
        data: Its bytes as they are to be parsed, where the caller changed them.
    """
    data = file_bytes(path) if data is None else data
    if _BINARY.search(data[:_HEADER_REACH]):
        return
    body = _COMMENTS.sub(b"", data)  # comments may hold brackets
    if body.count(b"(") != body.count(b")") or body.count(b"{") != body.count(b"}"):
        raise FrameError(f"{path}: truncated or corrupt (unbalanced brackets); expected a complete "
                         "OpenFOAM file")  # fmt: skip
    _check_list_counts(path, body)


def _check_list_counts(path: Path, body: bytes) -> None:
    """Each ``nonuniform List<...> N (...)`` of an ASCII field file must hold N values.

    foamlib does not check the count: a short list comes back as a ragged tuple (numpy then
    fails with "inhomogeneous shape") or takes its parser minutes. ``body`` is the file without
    comments; scalar lists hold numbers, others hold one ``( ... )`` group per value.
    """
    for m in _NONUNIFORM_LIST.finditer(body):
        start = m.end()
        if m.group(1) == b"scalar":
            end = body.find(b")", start)
            held = len(body[start:end].split())
        else:
            close = _GROUPS_END.search(body, start)
            end = close.end() if close else len(body)
            held = body.count(b"(", start, end)
        count = int(m.group(2))
        if held != count:
            key = _KEYWORD.search(body, max(m.start() - _KEYWORD_REACH, 0), m.start())
            what = printable(key.group(1)) if key else "a list"
            name = path.name.removesuffix(GZ)
            raise FrameError(f"{path}: the list holds {held} values, its count says {count} "
                             f"({what} of field {name} at time {path.parent.name})")  # fmt: skip
