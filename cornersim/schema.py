"""Declarative parameter specs: one place for a parameter's type, default, unit, range and doc.

A :class:`Field` says what one parameter may hold; a *spec* is a mapping of key -> Field, or a
dataclass whose fields were declared with :func:`param`. :func:`validate` checks a mapping (unknown
keys refused, defaults filled in, numbers made float) or a dataclass instance against a spec and
raises a one-line :class:`~cornersim.errors.CornersimError` naming the key the way the caller
names it (``name``: ``"config key cube.{key}"``, :func:`flag_names` for a CLI, ``"sensor
parameter '{key}'"``)::

    <name> must be <requirement>, got <value>

:func:`doc_table` renders a spec as a Markdown table, so the docs can be generated from it.
Cross-field rules (one key excluding another, a check that depends on a mode) stay with the
caller.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from cornersim.errors import CornersimError

#: Key of a dataclass field's metadata that holds its :class:`Field`.
METADATA_KEY = "cornersim.schema"

#: The forms of a distribution (a ``kind=dict`` Field): ``{form = value}``.
DISTRIBUTIONS = ("fixed", "uniform", "normal", "choice")

#: ``name`` argument of :func:`validate`: a format string with ``{key}``, or a callable.
Namer = str | Callable[[str], str]


@dataclass(frozen=True, kw_only=True)
class Field:
    """What one parameter may hold.

    Parameters
    ----------
    kind : type
        ``bool``, ``str``, ``int`` (an integral number, not a bool), ``float`` (any real number,
        not a bool; an int is accepted and made float by :func:`validate` on a mapping),
        ``list`` or ``tuple`` (either sequence is accepted), or ``dict``: a *distribution*, a
        table of one key, ``{fixed = x}``, ``{uniform = [a, b]}`` (a <= b), ``{normal = [mu,
        sigma]}`` (sigma >= 0) or ``{choice = [x, ...]}``, whose values ``item`` checks (see
        :data:`DISTRIBUTIONS`; a string ``item`` allows only ``fixed`` and ``choice``).
    default : Any
        Value filled in for a missing key (copied for lists).
    doc : str
        Meaning, for the docs table (the unit goes in ``unit``).
    unit : str
        Unit of a number, or of a sequence's items ('' for none).
    lo, hi : float or None
        Bounds of a number (None for unbounded); closed unless ``lo_open`` / ``hi_open``.
    finite : bool
        A number must be finite (nan and inf refused).
    integer : bool
        A number must be whole (``3.0`` passes; use ``kind=int`` to refuse floats).
    power_of_two : bool
        A number must be a whole power of two (1, 2, 4, ...).
    choices : tuple or None
        The only values allowed.
    also : tuple
        Values allowed besides the range (``0`` for "off").
    optional : bool
        None is allowed.
    nonempty : bool
        A string must hold a non-blank character; a sequence must hold an item.
    unique : bool
        A sequence's items must differ.
    item : Field or None
        What every item of a sequence must be.
    """

    kind: type
    default: Any = None
    doc: str = ""
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    finite: bool = True
    integer: bool = False
    power_of_two: bool = False
    choices: tuple | None = None
    also: tuple = ()
    optional: bool = False
    nonempty: bool = False
    unique: bool = False
    item: Field | None = None

    def describe(self) -> str:
        """The requirement in words, e.g. ``"a number in [0, 90) deg"``."""
        if self.choices is not None:
            text = "one of " + ", ".join(_show(c) for c in self.choices)
        elif self.kind is bool:
            text = "true or false"
        elif self.kind is str:
            text = "a non-empty string" if self.nonempty else "a string"
        elif self.kind is dict:
            forms = ("{fixed = x} or {choice = [x, ...]}" if self.item.kind is str else
                     "{fixed = x}, {uniform = [a, b]}, {normal = [mu, sigma]} or "
                     "{choice = [x, ...]}")
            text = f"a distribution {forms}, x {self.item.describe()}"
        elif self.kind in (list, tuple):
            text = "a non-empty list" if self.nonempty else "a list"
            if self.unique:
                text += " of distinct values"
            if self.item is not None:
                text += ", each " + self.item.describe()
        else:
            text = self._describe_number()
        return text + (", or none" if self.optional else "")

    def _describe_number(self) -> str:
        if self.power_of_two:
            text = "a power of two"
        elif self.kind is int or self.integer:
            text = "an integer"
        elif self.finite and (self.lo is None or self.hi is None):
            text = "a finite number"
        else:
            text = "a number"
        bounds = self.range_text()
        if bounds:
            text += f" {bounds}" + (f" {self.unit}" if self.unit else "")
        if self.also:
            text = " or ".join(_show(v) for v in self.also) + " or " + text
        return text

    def range_text(self) -> str:
        """The bounds alone: ``"> 0"``, ``"in [1, 16384]"``, ``"in (0, 50]"``, or ``""``."""
        if self.lo is not None and self.hi is not None:
            return (f"in {'(' if self.lo_open else '['}{_show(self.lo)}, "
                    f"{_show(self.hi)}{')' if self.hi_open else ']'}")
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {_show(self.lo)}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {_show(self.hi)}"
        return ""

    def type_name(self) -> str:
        """Type for the docs table: ``bool``, ``str``, ``int``, ``float``, ``list of float``."""
        if self.kind is dict:
            name = f"distribution of {self.item.type_name()}"
        elif self.kind in (list, tuple):
            name = "list" if self.item is None else f"list of {self.item.type_name()}"
        elif self.kind is float and (self.integer or self.power_of_two):
            name = "int"
        else:
            name = self.kind.__name__
        return name + (" or none" if self.optional else "")


def param(kind: type, default: Any, doc: str, **rules: Any) -> Any:
    """A dataclass field with its :class:`Field` (in the field's metadata) and its default.

    Use as ``n: int = param(int, 12, "poses", lo=1)``.
    """
    spec = Field(kind=kind, default=default, doc=doc, **rules)
    return dataclasses.field(default=default, metadata={METADATA_KEY: spec})


def spec_of(obj: Any) -> dict[str, Field]:
    """The spec of a dataclass (class or instance): its fields declared with :func:`param`."""
    return {f.name: f.metadata[METADATA_KEY] for f in dataclasses.fields(obj)
            if METADATA_KEY in f.metadata}


def flag_names(**overrides: str) -> Callable[[str], str]:
    """Namer for a CLI: key ``field_mm`` -> ``--field-mm``, unless ``overrides`` says else."""
    return lambda key: overrides.get(key, "--" + key.replace("_", "-"))


def check(field: Field, value: Any, name: str) -> None:
    """Raise a one-line CornersimError ``"<name> must be ..., got <value>"`` unless allowed."""
    bad = _offender(field, value)
    if bad is not _OK:
        shown = repr(bad) if isinstance(bad, str) else str(bad)
        raise CornersimError(f"{name} must be {field.describe()}, got {shown}")


def validate(values: Any, spec: Mapping[str, Field] | None = None,
             name: Namer = "{key}") -> dict[str, Any]:
    """Check ``values`` against ``spec`` and return them as a dict.

    Parameters
    ----------
    values : Mapping or dataclass instance
        A mapping: every key must be in ``spec``; missing keys get the default, and ``float``
        values become float. A dataclass instance: every spec field is checked (``spec``
        defaults to :func:`spec_of` the instance), values are returned as they are.
    spec : Mapping[str, Field], optional
        Key -> Field, in the order defaults are filled in.
    name : str or callable
        How the caller names a key in messages: a format string with ``{key}``, or a callable.

    Raises
    ------
    CornersimError
        One line naming the first unknown key or bad value.
    """
    named = _namer(name)
    if dataclasses.is_dataclass(values) and not isinstance(values, type):
        spec = spec_of(values) if spec is None else spec
        out = {key: getattr(values, key) for key in spec}
        for key, field in spec.items():
            check(field, out[key], named(key))
        return out
    if spec is None:
        raise TypeError("validate() needs a spec for a mapping")
    out = {}
    for key, value in values.items():
        if key not in spec:
            raise CornersimError(f"unknown {named(key)}; known: {', '.join(spec)}")
        field = spec[key]
        check(field, value, named(key))
        out[key] = float(value) if field.kind is float and value is not None else value
    for key, field in spec.items():
        if key not in out:
            out[key] = copy.copy(field.default)
    return out


def doc_table(spec: Any, name: Namer = "{key}") -> str:
    """A spec (a mapping, or a dataclass declared with :func:`param`) as a Markdown table.

    Columns: key (as ``name`` spells it), type, default, unit, allowed values, meaning.
    """
    if dataclasses.is_dataclass(spec):
        spec = spec_of(spec)
    named = _namer(name)
    rows = ["| key | type | default | unit | allowed | meaning |",
            "| --- | --- | --- | --- | --- | --- |"]
    for key, f in spec.items():
        unit = f.unit or (f.item.unit if f.item is not None else "")
        cells = (f"`{named(key)}`", f.type_name(), f"`{_toml(f.default)}`", unit,
                 _allowed(f), f.doc)
        rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(rows) + "\n"


# -- internals ------------------------------------------------------------------------------

_OK = object()


def _namer(name: Namer) -> Callable[[str], str]:
    if isinstance(name, str):
        return lambda key: name.format(key=key)
    return name


def _offender(f: Field, value: Any) -> Any:
    """``_OK`` if ``value`` is allowed, else the value (or the sequence item) at fault."""
    if value is None:
        return _OK if f.optional else value
    if not _is_kind(f.kind, value):
        return value
    if f.choices is not None and value not in f.choices:
        return value
    if f.kind is dict:
        return _distribution_offender(f, value)
    if f.kind in (list, tuple):
        return _sequence_offender(f, value)
    if f.kind is str:
        return value if f.nonempty and not value.strip() else _OK
    if f.kind is bool:
        return _OK
    return _OK if _number_ok(f, value) else value


def _sequence_offender(f: Field, value: Any) -> Any:
    if f.nonempty and not value:
        return value
    seen: list[Any] = []
    for v in value:
        if f.item is not None and _offender(f.item, v) is not _OK:
            return v
        if f.unique and v in seen:
            return v
        seen.append(v)
    return _OK


def _distribution_offender(f: Field, value: Mapping) -> Any:
    """``_OK`` for a one-key table ``{form = arg}`` whose values ``f.item`` allows."""
    if len(value) != 1 or next(iter(value)) not in DISTRIBUTIONS:
        return value
    ((form, arg),) = value.items()
    item = f.item

    def ok(v: Any) -> bool:
        return _offender(item, v) is _OK

    if form == "fixed":
        good = ok(arg)
    elif not isinstance(arg, list | tuple) or not arg:
        good = False
    elif form == "choice":
        good = all(ok(v) for v in arg)
    elif item.kind is str or len(arg) != 2:
        good = False
    elif form == "uniform":
        good = ok(arg[0]) and ok(arg[1]) and arg[0] <= arg[1]
    else:  # normal: [mu, sigma]
        good = ok(arg[0]) and _offender(Field(kind=float, lo=0.0), arg[1]) is _OK
    return _OK if good else value


def _number_ok(f: Field, x: Any) -> bool:
    if not math.isfinite(x):
        whole = f.integer or f.power_of_two
        return not (f.finite or whole or math.isnan(x)) and _in_range(f, x)
    if (f.integer or f.power_of_two) and x != int(x):
        return False
    if x in f.also:
        return True
    if f.power_of_two and (x < 1 or int(x) & (int(x) - 1)):
        return False
    return _in_range(f, x)


def _in_range(f: Field, x: float) -> bool:
    if f.lo is not None and (x <= f.lo if f.lo_open else x < f.lo):
        return False
    return not (f.hi is not None and (x >= f.hi if f.hi_open else x > f.hi))


def _is_kind(kind: type, value: Any) -> bool:
    if kind is bool:
        return isinstance(value, bool)
    if isinstance(value, bool):
        return False
    if kind is int:
        return isinstance(value, numbers.Integral)
    if kind is float:
        return isinstance(value, numbers.Real)
    if kind in (list, tuple):
        return isinstance(value, list | tuple)
    if kind is dict:
        return isinstance(value, Mapping)
    return isinstance(value, kind)


def _show(v: Any) -> str:
    """A bound, choice or default in words: strings quoted, floats short (``%g``)."""
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _toml(v: Any) -> str:
    """A default as TOML would spell it (``none`` for None)."""
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    text = _show(v)
    return text + ".0" if isinstance(v, float) and text.lstrip("-").isdigit() else text


def _allowed(f: Field) -> str:
    if f.kind in (list, tuple, dict):
        return _allowed(f.item) if f.item is not None else ""
    if f.choices is not None:
        return ", ".join(_show(c) for c in f.choices)
    if f.kind in (str, bool):
        return "non-empty" if f.nonempty else ""
    text = "power of two" if f.power_of_two else f.range_text()
    if f.also:
        text = " or ".join(_show(v) for v in f.also) + (f" or {text}" if text else "")
    return text
