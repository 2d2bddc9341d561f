"""OpenFOAM dictionaries as OpenFOAM reads them: foamlib parses, this module evaluates.

foamlib (1.7) parses a dictionary file into its entries, in order, but leaves what OpenFOAM does
while reading as written text: ``#include "file"`` is an entry named ``#include``, ``$rhoW`` is
the string ``"$rhoW"``, a keyword ``"(mixture|air)"`` is that string with its quotes. This
module evaluates foamlib's entries the way OpenFOAM's ``dictionary`` reads a stream:

- ``#include "file"``, ``#includeIfPresent "file"`` (or ``#sinclude``): the file's entries at that point of the
  current dictionary. Paths are relative to the including file, or start with ``<case>``,
  ``<constant>``, ``<system>``, ``$FOAM_CASE`` or ``$FOAM_ETC``; a path that leaves the case
  folder and OpenFOAM's ``etc`` folders (``etc_dirs``) is refused.
- ``#includeEtc "caseDicts/..."``: the file from OpenFOAM's ``etc`` folders (the first that has
  it; the user's ``~/.OpenFOAM`` is not searched: only the case and OpenFOAM's own files are read).
- ``$var`` (searched in the current dictionary, then each enclosing one), ``$a.b.c`` (``a``
  searched so, then ``b`` in it, ...), ``$:a.b`` (from the top), ``$.a`` (this dictionary only),
  ``$..a`` (the parent's), ``$/a/b`` and ``$../a`` (slash scoping); ``$FOAM_CASE`` and
  ``$FOAM_CASENAME`` when no entry has that name. A macro sees the entries read before it, as in
  OpenFOAM. ``$sub;`` as an entry copies the entries of dictionary ``sub`` into this one.
- Regex keywords, ``"(mixture|air)" {...}``: a lookup tries the literal keywords first, then the
  patterns, the last written first, each matched against the whole name (``Dictionary``).
- ``#inputMode merge|overwrite|protect|warn|error|default``: what a keyword given again does
  (merge, the default: sub-dictionaries merged, other values replaced). The mode holds to the end
  of the file read, includes too.
- ``#remove name``, ``#remove (a "b.*")``: entries removed from the current dictionary.
- ``#includeFunc``: skipped (function objects, not data).
- ``#calc``, ``#codeStream`` (they compile and run C++) and ``#eval``: never run. The entry
  they compute reads as refused: asking for it is a ``FrameError`` naming file, entry and
  directive, so a case reads where such entries are ones vfbubbles does not use (a coded
  function object in ``controlDict``). Verbatim code, ``#{ ... #}``, is text, never run either.
  Any other directive is refused where it stands (it could change what follows).

A sub-dictionary that cannot be evaluated (an included function-object file foamlib cannot
parse, an undefined macro in it, ...) reads as refused likewise, with its error: what it holds
is unknown, and nothing outside it depends on it. At the top of a file such an error stops the
file.

One gap is foamlib's: a keyword written twice in one file keeps only its last value (with a
warning), so ``#inputMode protect``, ``warn`` or ``error`` cannot see the first of the two in the
same file: such a file is refused rather than read differently from OpenFOAM.
"""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vfbubbles.core.frames import FrameError
from vfbubbles.io.readers.openfoam.files import existing, file_bytes, parsed, without_comments
from vfbubbles.io.readers.text import printable

#: Where OpenFOAM's ``etc`` folder is looked for when ``FOAM_ETC`` and ``WM_PROJECT_DIR`` are not
#: set: the Debian package, the openfoam.com and openfoam.org packages (in that order).
ETC_CANDIDATES = (
    "/usr/share/openfoam/etc",
    "/usr/lib/openfoam/openfoam*/etc",
    "/opt/openfoam*/etc",
)
#: Deepest chain of ``#include`` files (OpenFOAM has no limit; a loop is refused before it).
MAX_INCLUDE_DEPTH = 16
#: Directives that compute a value (``#calc`` and ``#codeStream`` compile and run C++).
CODE_DIRECTIVES = ("#calc", "#codeStream", "#eval")
#: Verbatim text, ``#{ ... #}`` (coded function objects, #codeStream): replaced by a string
#: before foamlib parses the file (it cannot), as it is never read.
_VERBATIM = re.compile(rb"#\{.*?#\}", re.S)
_VERBATIM_TEXT = b'"<verbatim code, not read>"'
#: ``#codeStream { ... }``: replaced by ``#codeStream "<code>"`` for foamlib likewise.
_CODE_STREAM = re.compile(rb"#codeStream\s*\{")
#: A macro alone on its line, ``$sub`` or ``${sub}`` without ``;`` (an entry of its entries):
#: given its ``;`` where foamlib cannot parse the file without (it reads the next line as its
#: value; tried only then, as a list may hold such lines).
_BARE_MACRO = re.compile(rb"^([ \t]*)\$\{?([\w.:/]+)\}?[ \t]*$", re.M)
#: ``${name}`` standing as a whole token: written ``$name`` for foamlib (the same macro).
_BRACED_MACRO = re.compile(rb"\$\{([\w.:/]+)\}(?=[\s;)}])")
#: The directives evaluated here (``#includeFunc`` is skipped); ``#sinclude`` is v1912's name
#: of ``#includeIfPresent``, ``#sincludeEtc`` that of an ``#includeEtc`` that may be absent.
INCLUDES = ("#include", "#includeIfPresent", "#sinclude", "#includeEtc", "#sincludeEtc")
_MAY_BE_ABSENT = ("#includeIfPresent", "#sinclude", "#sincludeEtc")
DIRECTIVES = (*INCLUDES, "#inputMode", "#remove", "#includeFunc")
INPUT_MODES = ("merge", "overwrite", "protect", "warn", "error", "default")
#: Path prefixes of ``#include`` and of file entries (``foamChemistryFile "<constant>/x"``).
_TAGS = ("<case>", "<constant>", "<system>")
_CASE_VARIABLES = ("$FOAM_CASE", "${FOAM_CASE}")
_ETC_VARIABLES = ("$FOAM_ETC", "${FOAM_ETC}")


def etc_dirs() -> tuple[Path, ...]:
    """OpenFOAM's ``etc`` folders that exist: ``$FOAM_ETC``, ``$WM_PROJECT_DIR/etc``, then the
    usual install places (``ETC_CANDIDATES``), without repeats, in that order."""
    found: list[Path] = []
    named = [os.environ.get("FOAM_ETC"), os.environ.get("WM_PROJECT_DIR")]
    named[1] = named[1] and str(Path(named[1]) / "etc")
    for pattern in [n for n in named if n] + list(ETC_CANDIDATES):
        for p in sorted(glob.glob(pattern)):
            path = Path(p).resolve()
            if path.is_dir() and path not in found:
                found.append(path)
    return tuple(found)


@dataclass
class _Reading:
    """The state of reading one dictionary file and what it includes.

    Attributes:
        case: The case folder (paths of ``#include`` must stay in it or in ``etc``).
        etc: OpenFOAM's ``etc`` folders.
        mode: The current ``#inputMode``.
        stack: The files being read, outermost first (a file that includes itself is refused).
        duplicates: For each file read that has a keyword twice, foamlib's warning about it.
    """

    case: Path
    etc: tuple[Path, ...]
    mode: str = "merge"
    stack: list[Path] = field(default_factory=list)
    duplicates: dict[Path, str] = field(default_factory=dict)

    @property
    def file(self) -> Path:
        return self.stack[-1]


def read_dictionary(
    path: str | os.PathLike, case: str | os.PathLike, etc: tuple[Path, ...] | None = None
) -> Dictionary:
    """Read one dictionary file and evaluate its directives and macros (see module doc).

    Args:
        path: The dictionary file (``constant/phaseProperties``; a ``.gz`` file is read too).
        case: The case folder: included files must lie in it or in ``etc``.
        etc: OpenFOAM's ``etc`` folders for ``#includeEtc``; default ``etc_dirs()``.

    Returns:
        The evaluated entries (the ``FoamFile`` headers left out).

    Raises:
        FrameError: naming the file (and line or entry) for a missing or corrupt file, a
            directive that runs code, an include outside the case, an undefined macro, ...
    """
    path = Path(path)
    reading = _Reading(Path(case).resolve(), etc_dirs() if etc is None else tuple(etc))
    entries: dict = {}
    _include(path, entries, [entries], reading)
    return Dictionary(entries, path)


class Dictionary(Mapping):
    """Evaluated dictionary entries, looked up as OpenFOAM does (literal keywords, then regex).

    Sub-dictionaries come back as ``Dictionary`` too, so that an error names the file and the
    entry's path in it (``thermophysicalProperties.gas: entry mixture/specie/molWeight``).

    Attributes:
        path: The file the entries were read from.
        scope: Keywords from the file's top down to this dictionary (() at the top).
    """

    def __init__(self, entries: Mapping, path: Path, scope: tuple[str, ...] = ()) -> None:
        self._entries = dict(entries)
        self.path = path
        self.scope = scope

    def key_of(self, keyword: str) -> str | None:
        """The stored keyword that ``keyword`` finds: itself, else the last matching pattern."""
        return matching_key(self._entries, keyword)

    def __getitem__(self, keyword: str):
        key = self.key_of(keyword)
        if key is None:
            raise KeyError(keyword)
        value = self._entries[key]
        if isinstance(value, Refused):
            raise FrameError(value.message)
        if isinstance(value, dict):
            return Dictionary(value, self.path, (*self.scope, keyword))
        return value

    def __contains__(self, keyword: object) -> bool:
        return isinstance(keyword, str) and self.key_of(keyword) is not None

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def where(self, keyword: str | None = None) -> str:
        """``FILE: entry a/b/keyword`` for a message (``FILE`` alone at the top, no keyword)."""
        names = [*self.scope, keyword] if keyword else list(self.scope)
        return (
            f"{self.path}: entry {'/'.join(printable(n) for n in names)}"
            if names
            else str(self.path)
        )

    def need(self, keyword: str):
        """The entry ``keyword``; FrameError naming file and entry when there is none."""
        try:
            return self[keyword]
        except KeyError:
            raise FrameError(f"{self.where(keyword)} is missing") from None

    def sub(self, keyword: str) -> Dictionary:
        """The sub-dictionary ``keyword``; FrameError when it is missing or not a dictionary."""
        value = self.need(keyword)
        if not isinstance(value, Dictionary):
            raise FrameError(f"{self.where(keyword)} is {printable(value)!r}, expected a "
                             "dictionary { ... }")  # fmt: skip
        return value

    def number(self, keyword: str) -> float:
        """The entry ``keyword`` as a number (a dimensioned ``[1 -3 0 0 0 0 0] 1000`` too)."""
        value = self.need(keyword)
        try:
            return scalar(value)
        except (TypeError, ValueError):
            raise FrameError(f"{self.where(keyword)} is {printable(value)!r}, expected a "
                             "number") from None  # fmt: skip

    def word(self, keyword: str) -> str:
        """The entry ``keyword`` as one word (``perfectGas``)."""
        value = self.need(keyword)
        if not isinstance(value, str) or not value or value.startswith('"'):
            raise FrameError(f"{self.where(keyword)} is {printable(value)!r}, expected one "
                             "word")  # fmt: skip
        return value


def scalar(value) -> float:
    """A number of foamlib: plain, dimensioned (``rho [1 -3 0 0 0] 1000``: ``.value`` or the
    last of its tokens)."""
    if hasattr(value, "value"):
        value = value.value
    if isinstance(value, list | tuple):
        value = value[-1]
    if isinstance(value, bool) or not isinstance(value, int | float | np.number):
        raise TypeError(f"not a number: {value!r}")
    return float(value)


def matching_key(entries: Mapping, keyword: str) -> str | None:
    """The keyword of ``entries`` that ``keyword`` finds: itself, else the last pattern (a quoted
    keyword, ``"(mixture|air)"``) that matches the whole of it; None when none does."""
    if keyword in entries:
        return keyword
    for key in reversed(list(entries)):
        if _is_pattern(key) and _full_match(key[1:-1], keyword):
            return key
    return None


def _is_pattern(key: object) -> bool:
    return isinstance(key, str) and len(key) >= 2 and key[0] == '"' and key[-1] == '"'


def _full_match(pattern: str, keyword: str) -> bool:
    try:
        return re.fullmatch(pattern, keyword) is not None
    except re.error:  # OpenFOAM would refuse the pattern; here it just matches nothing
        return False


# -- reading a file --------------------------------------------------------------------------------


def _include(path: Path, out: dict, scopes: list[dict], reading: _Reading) -> None:
    """Read file ``path`` into dictionary ``out`` (``scopes``: the top down to ``out``)."""
    found = existing(path)
    if found is None:
        raise FrameError(f"{path}: no such file")
    if found.resolve() in [p.resolve() for p in reading.stack]:
        raise FrameError(f"{reading.file}: #include of {found} includes itself")
    if len(reading.stack) >= MAX_INCLUDE_DEPTH:
        raise FrameError(f"{found}: included more than {MAX_INCLUDE_DEPTH} files deep")
    text = _without_code(file_bytes(found))
    try:
        content, said = parsed(found, text)
    except FrameError:
        if not _BARE_MACRO.search(text):
            raise
        # ``$sub`` alone on a line, OpenFOAM's entry of sub's entries, without its ";"
        content, said = parsed(found, _BARE_MACRO.sub(rb"\1$\2;", text))
    if not isinstance(content, Mapping):  # foamlib.loads gives a file of only data as the data
        content = {None: content}
    reading.stack.append(found)
    try:
        _refuse_lost_duplicates(found, said, reading)
        items = [(k, v) for k, v in content.items() if k != "FoamFile"]  # each file's header
        _read_entries(items, out, scopes, reading)
    finally:
        reading.stack.pop()


def _without_code(data: bytes) -> bytes:
    """A dictionary's bytes as foamlib can parse them: comments blanked, verbatim code and the
    body of ``#codeStream`` replaced by strings (never read, never run), ``${name}`` written
    ``$name`` (the same macro to OpenFOAM)."""
    text = _VERBATIM.sub(_VERBATIM_TEXT, without_comments(data))
    text = _BRACED_MACRO.sub(rb"$\1", text)
    while m := _CODE_STREAM.search(text):
        depth, i = 0, m.end() - 1
        while i < len(text):
            depth += {ord("{"): 1, ord("}"): -1}.get(text[i], 0)
            if depth == 0:
                break
            i += 1
        text = text[: m.start()] + b"#codeStream " + _VERBATIM_TEXT + text[i + 1 :]
    return text


@dataclass(frozen=True)
class Refused:
    """An entry computed by a directive that is not run (``#calc``, ``#codeStream``, ``#eval``).

    Attributes:
        message: What ``Dictionary`` raises when the entry is asked for.
    """

    message: str


def _refuse_lost_duplicates(path: Path, said: list[str], reading: _Reading) -> None:
    """foamlib keeps the last of a keyword written twice: refuse where OpenFOAM keeps the first."""
    modes = re.findall(rb"#inputMode\s+(\w+)", without_comments(file_bytes(path)))
    keeps_first = {m.decode() for m in modes} & {"protect", "warn", "error"}
    duplicates = [s for s in said if "Duplicate" in s]
    if duplicates:
        reading.duplicates[path] = duplicates[0]
    if keeps_first and duplicates:
        raise FrameError(f"{path}: a keyword is written twice in one file under #inputMode "
                         f"{sorted(keeps_first)[0]}, which foamlib cannot read as OpenFOAM does "
                         f"({printable(duplicates[0])})")  # fmt: skip


def _read_entries(items, out: dict, scopes: list[dict], reading: _Reading) -> None:
    """Evaluate foamlib's ``(keyword, value)`` pairs in order into ``out``."""
    for key, value in items:
        if not isinstance(key, str):  # data without a keyword in a dictionary file
            first = value[0] if type(value) is tuple and value else value
            if isinstance(first, str) and first.startswith("#"):  # foamlib: "#ifeq a b" is data
                raise FrameError(f"{reading.file}: directive {printable(first)} is not read "
                                 f"(read: {', '.join(DIRECTIVES)})")  # fmt: skip
            raise FrameError(f"{reading.file}: holds data without a keyword ({printable(value)!r})")
        if key.startswith("#"):
            _directive(key, value, out, scopes, reading)
        elif key.startswith("$") and value is None:  # "$sub;": the entries of sub, here
            found = _macro(key, scopes, reading)
            if not isinstance(found, dict):
                raise FrameError(f"{reading.file}: {printable(key)}; names {printable(found)!r}, "
                                 "not a dictionary")  # fmt: skip
            for k, v in found.items():
                _put(out, k, _copy(v), reading)
        else:
            _put(out, key, _value(value, out, scopes, reading, key), reading)


def _directive(key: str, value, out: dict, scopes: list[dict], reading: _Reading) -> None:
    here = reading.file
    if key in INCLUDES:
        target = _include_target(key, value, reading)
        if target is not None:
            _include(target, out, scopes, reading)
    elif key == "#inputMode":
        if value not in INPUT_MODES:
            raise FrameError(f"{here}: #inputMode {printable(value)!r}, expected one of "
                             f"{', '.join(INPUT_MODES)}")  # fmt: skip
        reading.mode = "merge" if value == "default" else value
    elif key == "#remove":
        names = value if isinstance(value, list) else [value]
        for name in names:
            for k in [k for k in out if _removes(name, k)]:
                del out[k]
    elif key == "#includeFunc":
        return  # a function object: not data
    elif key in CODE_DIRECTIVES:
        raise FrameError(f"{_refused(key, reading, '(where it stands)').message}")
    else:
        raise FrameError(f"{here}: directive {printable(key)} is not read (read: "
                         f"{', '.join(DIRECTIVES)})")  # fmt: skip


def _removes(name: object, key: str) -> bool:
    """Whether ``#remove name`` removes entry ``key`` (a quoted name is a pattern)."""
    if not isinstance(name, str):
        return False
    if _is_pattern(name):
        return key == name or _full_match(name[1:-1], key)
    return key == name


def _include_target(key: str, value, reading: _Reading) -> Path | None:
    """The file ``#include``, ``#includeIfPresent`` or ``#includeEtc`` names (None: absent and
    allowed to be)."""
    if not isinstance(value, str):
        raise FrameError(f"{reading.file}: {key} {printable(value)!r}: expected a file name")
    name = value.strip('"')
    if key in ("#includeEtc", "#sincludeEtc"):
        if Path(name).is_absolute():
            raise FrameError(f"{reading.file}: #includeEtc {printable(value)}: expected a path "
                             "inside OpenFOAM's etc folder")  # fmt: skip
        for etc in reading.etc:
            found = existing(etc / name)
            if found is not None:
                return resolve_path(str(found), reading.file, reading.case, reading.etc)
        if key in _MAY_BE_ABSENT:
            return None
        raise FrameError(f"{reading.file}: #includeEtc {printable(value)}: no such file in "
                         f"OpenFOAM's etc folders ({', '.join(map(str, reading.etc)) or 'none found'})")  # fmt: skip
    target = resolve_path(name, reading.file, reading.case, reading.etc)
    if existing(target) is None and key in _MAY_BE_ABSENT:
        return None
    return target


def resolve_path(text: str, file: Path, case: Path, etc: tuple[Path, ...]) -> Path:
    """A file named in a dictionary (``#include``, ``foamChemistryFile``), as OpenFOAM finds it.

    Args:
        text: The name as written, without quotes: relative to ``file``'s folder, or starting
            with ``<case>``, ``<constant>``, ``<system>``, ``$FOAM_CASE`` or ``$FOAM_ETC``.
        file: The dictionary file that names it.
        case: The case folder.
        etc: OpenFOAM's etc folders.

    Raises:
        FrameError: another variable, or a path outside the case and the etc folders.
    """
    name = text
    for tag in _TAGS:
        if name.startswith(tag):
            sub = tag.strip("<>")
            name = str(case if sub == "case" else case / sub) + name[len(tag) :]
    for var in _CASE_VARIABLES:
        name = name.replace(var, str(case))
    for var in _ETC_VARIABLES:
        if var in name:
            if not etc:
                raise FrameError(f"{file}: {printable(text)}: no OpenFOAM etc folder is installed")
            name = name.replace(var, str(etc[0]))
    if "$" in name or name.startswith("~"):
        raise FrameError(f"{file}: {printable(text)!r}: only $FOAM_CASE, $FOAM_ETC, <case>, "
                         "<constant> and <system> are expanded in file names")  # fmt: skip
    path = Path(name)
    if not path.is_absolute():
        path = file.parent / path
    real = path.resolve()
    allowed = [case.resolve(), *(e.resolve() for e in etc)]
    if not any(real.is_relative_to(a) for a in allowed):
        raise FrameError(f"{file}: {printable(text)!r} is outside the case and OpenFOAM's etc "
                         "folder: refused (a case only reads its own files)")  # fmt: skip
    return path


def _put(out: dict, key: str, value, reading: _Reading) -> None:
    """Enter ``key`` into ``out`` as the current ``#inputMode`` says."""
    if key not in out:
        out[key] = value
        return
    mode = reading.mode
    if mode == "error":
        raise FrameError(f"{reading.file}: {printable(key)} is given again under #inputMode error")
    if mode in ("protect", "warn"):
        return  # the first value stays (warn: OpenFOAM also prints a warning)
    if mode == "merge" and isinstance(out[key], dict) and isinstance(value, dict):
        for k, v in value.items():
            _put(out[key], k, v, reading)
        return
    del out[key]  # the new value, at the end, as OpenFOAM's dictionary order has it
    out[key] = value


def _value(value, out: dict, scopes: list[dict], reading: _Reading, key: str):
    """An entry's value with its macros expanded and sub-dictionaries evaluated."""
    if isinstance(value, Mapping):
        sub: dict = {}
        try:
            _read_entries(value.items(), sub, [*scopes, sub], reading)
        except FrameError as e:  # what it holds is unknown: refused when asked for
            return Refused(str(e))
        return sub
    first = value[0] if type(value) is tuple and value else value
    if isinstance(first, str) and first.startswith("#") and first != _VERBATIM_TEXT.decode():
        return _refused(first, reading, key)
    if isinstance(value, str):
        return _copy(_macro(value, scopes, reading)) if _is_macro(value) else value
    if type(value) in (list, tuple):  # not foamlib's named tuples (DimensionSet, Dimensioned)
        items: list = []
        for v in value:
            if isinstance(v, str) and _is_macro(v):
                found = _copy(_macro(v, scopes, reading))
                items.extend(found if isinstance(found, tuple) else [found])
            else:
                items.append(_value(v, out, scopes, reading, key))
        if isinstance(value, tuple):
            return items[0] if len(items) == 1 else tuple(items)
        return items
    return value


def _refused(directive: str, reading: _Reading, key: str) -> Refused:
    """The entry ``key`` computed by ``directive``: refused when asked for (``Refused``)."""
    where = f"{reading.file}: entry {printable(key)}: {printable(directive)}"
    if directive in CODE_DIRECTIVES[:2]:
        return Refused(f"{where} is not read (it compiles and runs code; vfbubbles never runs "
                       "code from a case): write the value instead")  # fmt: skip
    if directive in CODE_DIRECTIVES:
        return Refused(f"{where} is not read (expressions are not evaluated): write the value "
                       "instead")  # fmt: skip
    return Refused(f"{where} is not read (read: {', '.join(DIRECTIVES)})")


def _is_macro(token: str) -> bool:
    return len(token) > 1 and token[0] == "$"


def _macro(token: str, scopes: list[dict], reading: _Reading):
    """The value ``$name`` stands for, from the entries read so far (see module doc)."""
    name = token[1:]
    if name.startswith("{") and name.endswith("}"):
        name = name[1:-1]
    found = _lookup(name, scopes)
    if found is _MISSING:
        if name in ("FOAM_CASE", "FOAM_CASENAME"):
            return str(reading.case) if name == "FOAM_CASE" else reading.case.name
        lost = reading.duplicates.get(reading.file)
        why = f"; foamlib keeps only the last of a keyword written twice ({printable(lost)})"
        raise FrameError(f"{reading.file}: {printable(token)} is undefined (no entry of that "
                         f"name before it{why if lost else ''})")  # fmt: skip
    return found


_MISSING = object()


def _lookup(name: str, scopes: list[dict]):
    """Entry ``name`` seen from the innermost of ``scopes`` (top first), or ``_MISSING``."""
    if "/" in name:
        return _slash_lookup(name, scopes)
    if name.startswith(":"):
        return _dotted(name[1:], scopes[:1], recursive=False)
    dots = len(name) - len(name.lstrip("."))
    if dots:
        up = dots - 1
        if up >= len(scopes):
            return _MISSING
        return _dotted(name[dots:], scopes[: len(scopes) - up], recursive=False)
    for i in range(len(scopes) - 1, -1, -1):  # a keyword may hold dots itself (alpha.air)
        key = matching_key(scopes[i], name)
        if key is not None:
            return scopes[i][key]
    return _dotted(name, scopes, recursive=True)


def _dotted(name: str, scopes: list[dict], recursive: bool):
    """``a.b.c``: ``a`` in the innermost scope (then outer ones when ``recursive``), then down."""
    first, *rest = name.split(".")
    levels = range(len(scopes) - 1, -1, -1) if recursive else [len(scopes) - 1]
    for i in levels:
        key = matching_key(scopes[i], first)
        if key is None:
            continue
        value = scopes[i][key]
        for part in rest:
            if not isinstance(value, dict) or matching_key(value, part) is None:
                return _MISSING
            value = value[matching_key(value, part)]
        return value
    return _MISSING


def _slash_lookup(name: str, scopes: list[dict]):
    """``/a/b`` from the top, ``../a`` from the parent, ``a/b`` from here."""
    stack = scopes[:1] if name.startswith("/") else list(scopes)
    value = stack[-1]
    for part in [p for p in name.split("/") if p and p != "."]:
        if part == "..":
            if len(stack) < 2:
                return _MISSING
            stack.pop()
            value = stack[-1]
            continue
        if not isinstance(value, dict) or matching_key(value, part) is None:
            return _MISSING
        value = value[matching_key(value, part)]
        if isinstance(value, dict):
            stack.append(value)
    return value


def _copy(value):
    """A deep copy of an evaluated value (dicts and lists; other values are immutable)."""
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy(v) for v in value]
    if isinstance(value, tuple):
        return tuple(_copy(v) for v in value)
    return value
