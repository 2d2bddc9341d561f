"""One mechanism for parameter tables: typed dataclass fields, checked from TOML, shown as help.

Every parameter set of the package (the grid and SPH solvers' ``[solver]`` tables, the scene's
``[scene]`` and ``[outputs]`` tables, the bubble models' ``[bubbles]`` table) is a dataclass.
Its field types say what a table may hold; :func:`param` adds what the type cannot say (unit,
bounds, choices, a check, a doc line) as ``dataclasses.field`` metadata, and the default is
written once, there. :func:`from_table` builds the dataclass from a plain dict (a TOML table),
refusing every unknown key, wrong type, out-of-range value or unknown choice with one
:class:`ParamError` whose message names where the table came from, the dotted key, the value
given and what was expected, e.g.::

    pipe.toml [solver]: numerics.cfl = 1.5: expected a number in (0, 1]

Types understood: ``float`` (a finite number; an integer serves), ``int``, ``bool``, ``str``, a
``StrEnum`` (its values), ``X | None`` (None is the default only: TOML has no null), fixed
tuples ``tuple[float, float, float]`` (a list of that length), ``tuple[X, ...]`` (a list; of
tables when ``X`` is a dataclass) and nested dataclasses (a sub-table, checked recursively).
A field marked ``inline=True`` holds a dataclass whose keys sit in the parent table itself (a
box's ``lower`` and ``upper`` beside the inlet's other keys). Checks that tie several fields
together live in the dataclass's ``validate(self)`` method, which raises :class:`ParamError`
with a key relative to its own table; :func:`from_table` calls it and names the full key.

:func:`help_text` writes the argparse help of a field, ``"doc, unit (default X)"``, from its
metadata ``doc`` or else the first sentence of its entry in the class's ``Attributes:``
docstring section.

Example::

    @dataclass(frozen=True)
    class Numerics:
        '''Time stepping.

        Attributes:
            cfl: Courant number of the transport.
            max_dt: Largest time step.
        '''

        cfl: float = param(0.5, bounds="(0, 1]")
        max_dt: float = param(0.01, unit="s", bounds="> 0")

    from_table(Numerics, {"cfl": 0.3}, "scene.toml [numerics]")  # Numerics(cfl=0.3, max_dt=0.01)
    from_table(Numerics, {"cfl": 2}, "scene.toml [numerics]")
    # ParamError: scene.toml [numerics]: cfl = 2: expected a number in (0, 1]
    help_text(Numerics, "max_dt")  # 'Largest time step, s (default 0.01)'
"""

from __future__ import annotations

import dataclasses
import enum
import inspect
import math
import re
import types
import typing
from collections.abc import Callable
from dataclasses import MISSING, dataclass
from typing import Any

__all__ = [
    "Bounds",
    "ParamError",
    "check_table",
    "describe",
    "expected",
    "field_doc",
    "from_table",
    "help_text",
    "param",
]

#: Metadata keys of a :func:`param` field.
UNIT, BOUNDS, CHOICES, DOC, CHECK, INLINE = "unit", "bounds", "choices", "doc", "check", "inline"


class ParamError(ValueError):
    """A wrong parameter table: names where, the dotted key, the value and what was expected.

    Raised by a dataclass's ``validate`` with ``where`` empty and a key relative to its table;
    :func:`from_table` re-raises it with the table's source and the full key.

    Attributes:
        where: Where the table came from (file and table), or ``""``.
        key: Dotted key of the wrong value (``inlets[0].face``).
        value: The value given (None when the key is missing).
        expected: What was expected, a phrase (``"a number > 0"``).
        missing: Whether the key was required and missing.
        wrong_type: Whether the value's type was wrong (the message names the type given).
        unknown: Whether the key is not a parameter (``expected`` then lists the known keys).
    """

    def __init__(
        self,
        key: str,
        value: Any,
        expected: str,
        where: str = "",
        *,
        missing: bool = False,
        wrong_type: bool = False,
        unknown: bool = False,
    ) -> None:
        self.where, self.key, self.value, self.expected = where, key, value, expected
        self.missing, self.wrong_type, self.unknown = missing, wrong_type, unknown
        if missing:
            what = f"{key} is missing"
        elif wrong_type:
            name = type(value).__name__
            what = f"{key} = {value!r} is {'an' if name[0] in 'aeiou' else 'a'} {name}"
        else:
            what = f"{key} = {value!r}"
        text = f"{what}: expected {expected}"
        if unknown:
            text = f"unknown key {key!r} (given {value!r}); expected one of {expected}"
        super().__init__(f"{where}: {text}" if where else text)

    def within(self, where: str, prefix: str) -> ParamError:
        """The same error with its source and the key prefixed by the table's own key."""
        return ParamError(
            _join(prefix, self.key),
            self.value,
            self.expected,
            where,
            missing=self.missing,
            wrong_type=self.wrong_type,
            unknown=self.unknown,
        )


@dataclass(frozen=True)
class Bounds:
    """An interval of allowed numbers (either end may be open or absent).

    Attributes:
        lo: Lower end, or None.
        hi: Upper end, or None.
        lo_open: Whether ``lo`` itself is excluded.
        hi_open: Whether ``hi`` itself is excluded.
    """

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    @classmethod
    def parse(cls, text: str) -> Bounds:
        """Bounds from ``"(0, 1]"``, ``"[0, 1e-3]"``, ``"> 0"``, ``">= 1"``, ``"< 1"``, ``"<= 1"``."""
        t = text.strip()
        m = re.fullmatch(r"([\[(])\s*(\S+)\s*,\s*(\S+)\s*([\])])", t)
        if m:
            return cls(float(m[2]), float(m[3]), m[1] == "(", m[4] == ")")
        m = re.fullmatch(r"([<>]=?)\s*(\S+)", t)
        if not m:
            raise ValueError(f"bounds {text!r}: expected '(lo, hi]' or '> lo' and the like")
        v = float(m[2])
        if m[1].startswith(">"):
            return cls(lo=v, lo_open=m[1] == ">")
        return cls(hi=v, hi_open=m[1] == "<")

    def contains(self, v: float) -> bool:
        """Whether ``v`` is inside."""
        if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
            return False
        return not (self.hi is not None and (v > self.hi or (self.hi_open and v == self.hi)))

    def text(self) -> str:
        """``"in (0, 1]"`` or ``"> 0"``: what follows "a number"."""
        if self.lo is not None and self.hi is not None:
            left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
            return f"in {left}{_num(self.lo)}, {_num(self.hi)}{right}"
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {_num(self.lo)}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {_num(self.hi)}"
        return "finite"


def _num(v: float) -> str:
    """A bound as written in a scene file: ``0`` not ``0.0``."""
    return str(int(v)) if v == int(v) and abs(v) < 1e6 else repr(v)


def param(
    default: Any = MISSING,
    *,
    default_factory: Callable[[], Any] | Any = MISSING,
    unit: str = "",
    bounds: str | Bounds | None = None,
    choices: tuple[str, ...] | None = None,
    doc: str = "",
    check: Callable[[Any], str | None] | None = None,
    inline: bool = False,
) -> Any:
    """A dataclass field with the metadata :func:`from_table` and :func:`help_text` read.

    Args:
        default: The default value (omit, with no ``default_factory``, for a required key).
        default_factory: Makes the default (for mutable or nested defaults).
        unit: SI unit of the value (``"m"``, ``"kg/m^3"``), shown in help.
        bounds: Allowed interval, as :meth:`Bounds.parse` text or a :class:`Bounds`; applied to
            each element of a tuple.
        choices: Allowed strings (each element of a tuple of strings).
        doc: Help line; default: the field's entry in the class's ``Attributes:`` docstring.
        check: ``check(value) -> None`` when right, else the phrase of what was expected.
        inline: The field is a dataclass whose keys sit in the parent table itself.

    Returns:
        A ``dataclasses.field``.
    """
    if isinstance(bounds, str):
        bounds = Bounds.parse(bounds)
    meta = {UNIT: unit, BOUNDS: bounds, CHOICES: choices, DOC: doc, CHECK: check, INLINE: inline}
    return dataclasses.field(default=default, default_factory=default_factory, metadata=meta)


# -- types -------------------------------------------------------------------------------------


def _optional_inner(tp: Any) -> Any:
    """``X`` of ``X | None`` (``Optional[X]``), else ``tp``."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return tp


def _is_enum(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, enum.Enum)


_SCALAR_TEXT = {float: "a finite number (float)", int: "an integer (int)",
                bool: "true or false (bool)", str: "a string (str)"}  # fmt: skip
_PLURAL_TEXT = {float: "finite numbers", int: "integers", bool: "booleans", str: "strings"}


def describe(tp: Any) -> str:
    """What a value of type ``tp`` is, in words (``"a list of 3 integers"``)."""
    tp = _optional_inner(tp)
    if dataclasses.is_dataclass(tp):
        return f"a table with keys {[f.name for f in dataclasses.fields(tp)]}"
    if _is_enum(tp):
        return f"one of {[e.value for e in tp]}"
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            if dataclasses.is_dataclass(args[0]):
                keys = [f.name for f in dataclasses.fields(args[0])]
                return f"an array of tables ([[...]]) with keys {keys}"
            return f"a list of {_PLURAL_TEXT.get(args[0], describe(args[0]))}"
        return f"a list of {len(args)} {_PLURAL_TEXT.get(args[0], describe(args[0]))}"
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return " or ".join(describe(a) for a in typing.get_args(tp) if a is not type(None))
    return _SCALAR_TEXT.get(tp, getattr(tp, "__name__", str(tp)))


def _scalar(tp: Any, value: Any, key: str) -> Any:
    """``value`` as a scalar of ``tp``, or a ParamError naming ``key``."""
    ok = {
        float: lambda v: isinstance(v, int | float) and not isinstance(v, bool),
        int: lambda v: isinstance(v, int) and not isinstance(v, bool),
        bool: lambda v: isinstance(v, bool),
        str: lambda v: isinstance(v, str),
    }
    if _is_enum(tp):
        if not isinstance(value, str):
            raise ParamError(key, value, describe(tp), wrong_type=True)
        if value not in [e.value for e in tp]:
            raise ParamError(key, value, describe(tp))
        return tp(value)
    if tp not in ok:
        raise TypeError(f"unsupported parameter type {tp!r} of {key}")  # pragma: no cover
    if not ok[tp](value):
        raise ParamError(key, value, describe(tp), wrong_type=True)
    if tp is float:
        if not math.isfinite(value):
            raise ParamError(key, value, describe(tp))
        return float(value)
    return value


def _convert(tp: Any, value: Any, key: str, where: str) -> Any:
    """``value`` converted to ``tp`` (recursing into tables), or a ParamError naming ``key``."""
    tp = _optional_inner(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ParamError(key, value, describe(tp), wrong_type=True)
        return _build(tp, value, where, key)
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ParamError(key, value, describe(tp), wrong_type=True)
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(value)
        elif len(value) != len(args):
            raise ParamError(key, value, describe(tp))
        try:
            return tuple(
                _convert(a, v, f"{key}[{i}]", where)
                for i, (a, v) in enumerate(zip(args, value, strict=True))
            )
        except ParamError:  # a list of numbers is named whole, an array of tables by item
            if dataclasses.is_dataclass(args[0]):
                raise
            raise ParamError(key, list(value), describe(tp)) from None
    if typing.get_origin(tp) in (typing.Union, types.UnionType):  # e.g. ``int | str``
        for arg in typing.get_args(tp):
            try:
                return _convert(arg, value, key, where)
            except ParamError:
                continue
        raise ParamError(key, value, describe(tp), wrong_type=True)
    return _scalar(tp, value, key)


def _check_value(f: dataclasses.Field, tp: Any, value: Any, raw: Any, key: str) -> None:
    """The metadata checks (bounds, choices, check) of field ``f`` on a converted value."""
    meta = f.metadata
    items = value if isinstance(value, tuple) else (value,)
    bounds: Bounds | None = meta.get(BOUNDS)
    if bounds is not None and not all(bounds.contains(v) for v in items):
        raise ParamError(key, raw, expected(f, tp))
    choices = meta.get(CHOICES)
    if choices is not None and not all(v in choices for v in items):
        raise ParamError(key, raw, expected(f, tp))
    check = meta.get(CHECK)
    if check is not None:
        err = check(value)
        if err is not None:
            raise ParamError(key, raw, err)


def expected(f: dataclasses.Field, tp: Any) -> str:
    """What field ``f`` of type ``tp`` wants, in words, with its bounds or choices."""
    tp = _optional_inner(tp)
    bounds: Bounds | None = f.metadata.get(BOUNDS)
    choices = f.metadata.get(CHOICES)
    if typing.get_origin(tp) is tuple:
        if bounds is not None:
            return f"{describe(tp)}, each {bounds.text()}"
        if choices is not None:
            return f"{describe(tp)}, each one of {list(choices)}"
        return describe(tp)
    if choices is not None:
        return f"one of {list(choices)}"
    if bounds is not None:
        return f"{'an integer' if tp is int else 'a number'} {bounds.text()}"
    return describe(tp)


def _join(prefix: str, key: str) -> str:
    if not prefix:
        return key
    return f"{prefix}{key}" if key.startswith("[") else f"{prefix}.{key}"


def _required(f: dataclasses.Field) -> bool:
    return f.default is MISSING and f.default_factory is MISSING


def _inline_keys(f: dataclasses.Field, hints: dict) -> tuple[str, ...]:
    return tuple(g.name for g in dataclasses.fields(_optional_inner(hints[f.name])))


def check_table(
    cls: type, table: Any, where: str, prefix: str = "", *, coerce: bool = True
) -> dict[str, Any]:
    """The checked keyword arguments of ``cls`` that ``table`` gives (omitted keys left out).

    Args:
        cls: A dataclass.
        table: The table (a dict; anything else is refused).
        where: Where the table came from (``"pipe.toml [solver]"``), the start of every message.
        prefix: Dotted key of the table itself (``"inlets[0]"``), or ``""`` for the top.
        coerce: Whether values become their field's type (an integer for a float field becomes a
            float); False passes the table's own values on, after the checks.

    Raises:
        ParamError: unknown key, missing required key, wrong type, bound, choice or check.
    """
    if not isinstance(table, dict):
        raise ParamError(prefix or "the table", table, describe(cls), where, wrong_type=True)
    hints = typing.get_type_hints(cls)
    flds = dataclasses.fields(cls)
    known = [
        k for f in flds for k in (_inline_keys(f, hints) if f.metadata.get(INLINE) else (f.name,))
    ]
    for k, v in table.items():
        if k not in known:
            raise ParamError(_join(prefix, k), v, str(sorted(known)), where, unknown=True)
    kwargs: dict[str, Any] = {}
    for f in flds:
        key = _join(prefix, f.name)
        if f.metadata.get(INLINE):
            sub = {k: table[k] for k in _inline_keys(f, hints) if k in table}
            if sub or _required(f):
                kwargs[f.name] = _build(_optional_inner(hints[f.name]), sub, where, prefix)
            continue
        if f.name not in table:
            if _required(f):
                raise ParamError(key, None, expected(f, hints[f.name]), where, missing=True)
            continue
        raw = table[f.name]
        try:
            value = _convert(hints[f.name], raw, key, where)
            _check_value(f, hints[f.name], value, raw, key)
        except ParamError as e:
            raise (e if e.where else e.within(where, "")) from None
        kwargs[f.name] = value if coerce else raw
    return kwargs


def _build(cls: type, table: Any, where: str, prefix: str) -> Any:
    obj = cls(**check_table(cls, table, where, prefix))
    validate = getattr(obj, "validate", None)
    if validate is not None:
        try:
            validate()
        except ParamError as e:
            raise e.within(where, prefix) from None
    return obj


def from_table(cls: type, table: Any, where: str, prefix: str = "") -> Any:
    """``cls`` built from ``table`` (omitted keys take their defaults), checked recursively.

    After each dataclass is built, its ``validate()`` method (if it has one) checks what ties
    its fields together.

    Args:
        cls: A dataclass whose fields are typed (and maybe made with :func:`param`).
        table: The table, a dict as ``tomllib`` gives it.
        where: Where the table came from, the start of every message.
        prefix: Dotted key of the table itself, or ``""``.

    Raises:
        ParamError: naming ``where``, the dotted key, the value given and what was expected.
    """
    return _build(cls, table, where, prefix)


# -- help --------------------------------------------------------------------------------------


def field_doc(cls: type, name: str) -> str:
    """The doc of field ``name``: its metadata ``doc``, else its ``Attributes:`` docstring entry."""
    for f in dataclasses.fields(cls):
        if f.name == name and f.metadata.get(DOC):
            return f.metadata[DOC]
    lines = inspect.cleandoc(cls.__doc__ or "").splitlines()
    entry: list[str] = []
    in_attrs = False
    for line in lines:
        if line.strip() == "Attributes:":
            in_attrs = True
        elif in_attrs and entry and line.startswith("        "):
            entry.append(line.strip())
        elif in_attrs and entry:
            break
        elif in_attrs and line.strip().startswith(f"{name}:"):
            entry.append(line.strip()[len(name) + 1 :].strip())
    return " ".join(entry)


#: The end of a docstring's first sentence: a full stop before a capital, not after "Eq" and the
#: like (a reference, "Eq. 7", is no sentence end).
_SENTENCE_END = re.compile(r"(?<!\bEq)(?<!\bSec)(?<!\bFig)(?<!\be\.g)(?<!\bi\.e)\.\s+(?=[A-Z0-9(])")


def help_text(cls: type, name: str) -> str:
    """The argparse help of field ``name`` of dataclass ``cls``: ``"doc, unit (default X)"``.

    ``doc`` is the first sentence of :func:`field_doc`; the unit comes from the field's metadata
    (left out when there is none or the doc already ends with it).
    """
    f = next(g for g in dataclasses.fields(cls) if g.name == name)
    doc = field_doc(cls, name)
    first = _SENTENCE_END.split(doc.replace("``", ""), maxsplit=1)[0].rstrip(".")
    unit = f.metadata.get(UNIT, "")
    if unit and not re.search(rf"(^|[ ,(]){re.escape(unit)}([ ,;)]|$)", first):
        first = f"{first}, {unit}"
    if f.default is not MISSING:
        default = f.default
    elif f.default_factory is not MISSING:
        default = f.default_factory()
    else:
        return f"{first} (required)"
    shown = default.value if isinstance(default, enum.Enum) else default
    return f"{first} (default {shown})"
