"""Declared configuration fields, checked on load: one reader for every file kind.

A file kind declares its keys once, as a :class:`Table` of fields (types, finite ranges,
ordered pairs, choices, defaults); :meth:`Table.check` validates a parsed document against
it and returns plain Python values with the defaults filled in. Every problem is a
:class:`~picker.errors.ConfigError` that names the file, the dotted key and the value; an
unknown key or table is an error with a "did you mean" suggestion, so a typo never falls
back to a default silently. Rules between fields (a fiducial smaller than its block) stay
in each loader, which raises :func:`config_error` for them.

>>> SCHEMA = Table({"gain": Num(gt=0), "steps": Int(ge=1, default=10)})
>>> SCHEMA.check({"gain": 2}, "demo.toml")
{'gain': 2.0, 'steps': 10}
>>> SCHEMA.check({"gain": float("nan")}, "demo.toml")
Traceback (most recent call last):
    ...
picker.errors.ConfigError: demo.toml: gain: expected a finite number, got nan
>>> SCHEMA.check({"gain": 1, "step": 3}, "demo.toml")
Traceback (most recent call last):
    ...
picker.errors.ConfigError: demo.toml: step: unknown key (did you mean 'steps'?); known: gain, steps
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from picker.errors import ConfigError

__all__ = [
    "REQUIRED",
    "Anything",
    "Bool",
    "Color",
    "Field",
    "Int",
    "Matrix",
    "Num",
    "OneOf",
    "Pair",
    "Seq",
    "Str",
    "Table",
    "Tables",
    "brief",
    "config_error",
    "did_you_mean",
]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: The default of a field that must be given.
REQUIRED: Any = _Required()


def brief(value: object, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters for messages."""
    s = repr(value)
    return s if len(s) <= limit else s[: limit - 3] + "..."


def config_error(path: str | Path, key: str | None, problem: str) -> ConfigError:
    """The error for ``key`` of the file at ``path`` (for rules between fields)."""
    return ConfigError(path, problem, key=key or None)


def did_you_mean(name: str, known: list[str] | set[str] | tuple[str, ...]) -> str:
    """`` (did you mean 'x'?)`` for the closest known name, or ``""``.

    >>> did_you_mean("max_velocty", ["max_velocity", "max_acceleration"])
    " (did you mean 'max_velocity'?)"
    """
    # 0.7: "turtel" -> "turtle", "onstop" -> "on_stop", but not "AX-12" -> "MX-28".
    close = difflib.get_close_matches(name, sorted(known), n=1, cutoff=0.7)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _join(key: str, sub: str) -> str:
    return f"{key}.{sub}" if key else sub


class Field:
    """One key's declaration: its type and range, and its default (``REQUIRED``: none)."""

    def __init__(self, *, default: Any = REQUIRED) -> None:
        self.default = default

    @property
    def required(self) -> bool:
        """Whether the key must be present."""
        return self.default is REQUIRED

    def describe(self) -> str:
        """What a valid value is, for messages ("a number in [0, 1]")."""
        raise NotImplementedError

    def check(self, value: Any, path: str | Path, key: str) -> Any:
        """The validated value (converted: floats, tuples), or a ConfigError."""
        raise NotImplementedError

    def fail(
        self, path: str | Path, key: str, value: Any, problem: str | None = None
    ) -> ConfigError:
        """The error for a bad ``value`` at ``key``."""
        return config_error(
            path, key, f"{problem or 'expected ' + self.describe()}, got {brief(value)}"
        )


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class Num(Field):
    """A finite number (float), optionally bounded: ``ge``/``gt`` below, ``le``/``lt`` above,
    or one of ``choices``.

    NaN and infinities are always rejected: no setting of the project means "unbounded"
    in a file, and a NaN passes every comparison unnoticed.
    """

    integer = False

    def __init__(
        self,
        *,
        ge: float | None = None,
        gt: float | None = None,
        le: float | None = None,
        lt: float | None = None,
        choices: tuple[float, ...] | None = None,
        default: Any = REQUIRED,
    ) -> None:
        super().__init__(default=default)
        self.ge, self.gt, self.le, self.lt = ge, gt, le, lt
        self.choices = choices

    def _kind(self) -> str:
        return "an integer" if self.integer else "a number"

    def _range(self) -> str:
        lo = (
            f"[{self.ge:g}"
            if self.ge is not None
            else f"({self.gt:g}"
            if self.gt is not None
            else ""
        )
        hi = (
            f"{self.le:g}]"
            if self.le is not None
            else f"{self.lt:g})"
            if self.lt is not None
            else ""
        )
        if lo and hi:
            return f"in {lo}, {hi}"
        if self.gt == 0:
            return "positive"
        if self.ge == 0:
            return ">= 0"
        if lo:
            return (">= " if self.ge is not None else "> ") + lo[1:]
        if hi:
            return ("<= " if self.le is not None else "< ") + hi[:-1]
        return ""

    def describe(self) -> str:
        if self.choices is not None:
            return f"one of {', '.join(str(c) if self.integer else f'{c:g}' for c in self.choices)}"
        r = self._range()
        if r == "positive":
            return f"a positive {self._kind()[3:]}"
        return f"{self._kind()} {r}" if r else self._kind()

    def in_range(self, v: float) -> bool:
        """Whether the finite number ``v`` lies within the bounds."""
        return not (
            (self.ge is not None and v < self.ge)
            or (self.gt is not None and v <= self.gt)
            or (self.le is not None and v > self.le)
            or (self.lt is not None and v >= self.lt)
        )

    def check(self, value: Any, path: str | Path, key: str) -> Any:
        if self.integer:
            if not isinstance(value, int) or isinstance(value, bool):
                raise self.fail(path, key, value, "expected an integer")
        elif not _is_number(value):
            raise self.fail(path, key, value, "expected a number")
        elif not math.isfinite(value):
            raise self.fail(path, key, value, "expected a finite number")
        if self.choices is not None and value not in self.choices:
            raise self.fail(path, key, value)
        if not self.in_range(value):
            raise self.fail(path, key, value, f"must be {self._range()}")
        return int(value) if self.integer else float(value)


class Int(Num):
    """An integer (a TOML integer: ``3.0`` is not one), optionally bounded like :class:`Num`."""

    integer = True


class Bool(Field):
    """``true`` or ``false``."""

    def describe(self) -> str:
        return "true or false"

    def check(self, value: Any, path: str | Path, key: str) -> Any:
        if not isinstance(value, bool):
            raise self.fail(path, key, value)
        return value


class Str(Field):
    """A non-empty string, optionally one of ``choices``."""

    def __init__(self, *, choices: tuple[str, ...] | None = None, default: Any = REQUIRED) -> None:
        super().__init__(default=default)
        self.choices = choices

    def describe(self) -> str:
        return f"one of {list(self.choices)}" if self.choices else "a non-empty string"

    def check(self, value: Any, path: str | Path, key: str) -> Any:
        if not isinstance(value, str) or not value:
            raise self.fail(path, key, value)
        if self.choices is not None and value not in self.choices:
            raise self.fail(
                path, key, value, f"expected {self.describe()}{did_you_mean(value, self.choices)}"
            )
        return value


class Seq(Field):
    """A list of ``item`` values, returned as a tuple.

    Args:
        item: the declaration of each element.
        length: exact length, or None.
        min_len, max_len: bounds on the length.
        unique: no element twice.
        what: how messages show the expected list (default ``"a list of ..."``).
    """

    def __init__(
        self,
        item: Field,
        *,
        length: int | None = None,
        min_len: int = 0,
        max_len: int | None = None,
        unique: bool = False,
        what: str | None = None,
        default: Any = REQUIRED,
    ) -> None:
        super().__init__(default=default)
        self.item, self.length, self.unique, self.what = item, length, unique, what
        self.min_len = length if length is not None else min_len
        self.max_len = length if length is not None else max_len

    def describe(self) -> str:
        if self.what:
            return self.what
        n = f"{self.length} " if self.length is not None else ""
        return f"a list of {n}values, each {self.item.describe()}"

    def check(self, value: Any, path: str | Path, key: str) -> Any:
        if not isinstance(value, list):
            raise self.fail(path, key, value)
        n = len(value)
        if n < self.min_len or (self.max_len is not None and n > self.max_len):
            raise self.fail(path, key, value)
        out = []
        for i, v in enumerate(value):
            try:
                out.append(self.item.check(v, path, f"{key}[{i}]"))
            except ConfigError as e:
                # Name the whole list: "[1, nan]" says more than its element alone.
                raise config_error(
                    path, key, f"{e.problem} (element {i} of {brief(value)})"
                ) from None
        if self.unique and len(set(out)) != len(out):
            raise self.fail(path, key, value, "expected no value twice")
        return tuple(out)


class Pair(Seq):
    """Two numbers ``[a, b]``; ``ordered`` requires ``a <= b`` (``strict``: ``a < b``)."""

    def __init__(
        self,
        item: Field | None = None,
        *,
        ordered: bool = True,
        strict: bool = False,
        names: tuple[str, str] = ("min", "max"),
        default: Any = REQUIRED,
    ) -> None:
        super().__init__(item or Num(), length=2, default=default)
        self.ordered, self.strict, self.names = ordered, strict, names

    def describe(self) -> str:
        a, b = self.names
        rel = " < " if self.strict else " <= "
        order = f" with {a}{rel}{b}" if self.ordered else ""
        return f"[{a}, {b}]{order}, each {self.item.describe()}"

    def check(self, value: Any, path: str | Path, key: str) -> Any:
        a, b = super().check(value, path, key)
        if self.ordered and (a >= b if self.strict else a > b):
            raise self.fail(path, key, value)
        return a, b


class Color(Seq):
    """An RGB colour ``[r, g, b]`` of integers 0..255, returned as given (RGB)."""

    def __init__(self, *, default: Any = REQUIRED) -> None:
        super().__init__(
            Int(ge=0, le=255), length=3, what="[r, g, b] with 0..255 integers", default=default
        )


class Matrix(Field):
    """A ``rows x cols`` array of finite numbers (nested lists), returned as tuples of rows.

    Args:
        rows: the number of rows, or None for any number >= 1 ("N").
        cols: the number of columns.
    """

    def __init__(self, rows: int | None, cols: int, *, default: Any = REQUIRED) -> None:
        super().__init__(default=default)
        self.rows, self.cols = rows, cols

    def describe(self) -> str:
        return f"a {self.rows if self.rows is not None else 'N'} x {self.cols} array of numbers"

    def check(self, value: Any, path: str | Path, key: str) -> Any:
        ok = (
            isinstance(value, list)
            and len(value) >= 1
            and (self.rows is None or len(value) == self.rows)
            and all(isinstance(r, list) and len(r) == self.cols for r in value)
            and all(_is_number(x) for r in value for x in r)
        )
        if not ok:
            raise self.fail(path, key, value)
        if not all(math.isfinite(x) for r in value for x in r):
            raise self.fail(path, key, value, "expected finite numbers (no nan or inf)")
        return tuple(tuple(float(x) for x in r) for r in value)


class Anything(Field):
    """A key whose value another reader checks (e.g. the scene's ``[detector]`` table)."""

    def describe(self) -> str:
        return "anything"

    def check(self, value: Any, path: str | Path, key: str) -> Any:
        return value


class OneOf(Field):
    """The first of ``options`` that accepts the value (e.g. a number or a table)."""

    def __init__(self, *options: Field, default: Any = REQUIRED) -> None:
        super().__init__(default=default)
        self.options = options

    def describe(self) -> str:
        return " or ".join(o.describe() for o in self.options)

    def check(self, value: Any, path: str | Path, key: str) -> Any:
        errors = []
        for o in self.options:
            try:
                return o.check(value, path, key)
            except ConfigError as e:
                errors.append(e)
        # One option fitting the value's kind gives the most precise message.
        kinds = [o for o in self.options if isinstance(value, dict) == isinstance(o, Table)]
        if len(kinds) == 1:
            raise errors[self.options.index(kinds[0])]
        raise self.fail(path, key, value)


class Table(Field):
    """A TOML table with declared keys; unknown keys are errors with a suggestion.

    Args:
        fields: key -> declaration.
        open: accept undeclared keys (returned unchecked).
        what: the name messages use for a missing or mistyped table (default ``[key]``).
        default: when the whole table may be absent: ``{}`` fills in every field's default.
    """

    def __init__(
        self,
        fields: Mapping[str, Field],
        *,
        open: bool = False,
        default: Any = REQUIRED,
    ) -> None:
        super().__init__(default=default)
        self.fields = dict(fields)
        self.open = open

    def describe(self) -> str:
        return "a table"

    def _unknown(self, path: str | Path, key: str, name: str, value: Any) -> ConfigError:
        known = sorted(self.fields)
        what = "table" if isinstance(value, dict) else "key"
        return config_error(
            path,
            _join(key, name),
            f"unknown {what}{did_you_mean(name, known)}; known: {', '.join(known)}",
        )

    def check(self, value: Any, path: str | Path, key: str = "") -> Any:
        if not isinstance(value, dict):
            what = f"a table [{key}]" if key else "a document of keys and tables"
            raise config_error(path, key, f"expected {what}, got {brief(value)}")
        out: dict[str, Any] = {}
        for name in value:
            if name not in self.fields and not self.open:
                raise self._unknown(path, key, name, value[name])
        for name, f in self.fields.items():
            sub = _join(key, name)
            if name in value:
                out[name] = f.check(value[name], path, sub)
            elif f.required:
                if isinstance(f, Table):
                    raise config_error(path, sub, f"missing [{sub}] table")
                if isinstance(f, Tables):
                    raise config_error(path, sub, f"missing [[{sub}]] entries")
                raise config_error(path, sub, "missing")
            elif isinstance(f, Table) and isinstance(f.default, dict):
                out[name] = f.check(f.default, path, sub)
            else:
                out[name] = f.default
        if self.open:
            out.update({k: v for k, v in value.items() if k not in self.fields})
        return out


class Tables(Field):
    """An array of tables ``[[key]]``, each checked against ``table``; returns a tuple.

    Args:
        table: each entry's declaration.
        min_len: fewest entries.
        label: the entry's name in messages, from its index and raw table
            (default ``key[i]``).
    """

    def __init__(
        self,
        table: Table,
        *,
        min_len: int = 0,
        label: Callable[[str, int, dict[str, Any]], str] | None = None,
        default: Any = REQUIRED,
    ) -> None:
        super().__init__(default=default)
        self.table, self.min_len = table, min_len
        self.label = label or (lambda key, i, raw: f"{key}[{i}]")

    def describe(self) -> str:
        return "an array of tables"

    def check(self, value: Any, path: str | Path, key: str) -> Any:
        if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
            raise config_error(
                path, key, f"expected an array of tables [[{key}]], got {brief(value)}"
            )
        if len(value) < self.min_len:
            raise config_error(path, key, f"expected at least {self.min_len} [[{key}]] entries")
        return tuple(self.table.check(t, path, self.label(key, i, t)) for i, t in enumerate(value))
