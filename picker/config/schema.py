"""Declared configuration fields, checked on load: one reader for every file kind.

A file kind declares its keys once, as a :class:`TableSchema` of fields (types, finite ranges,
ordered pairs, choices, defaults); :meth:`TableSchema.check` validates a parsed document against
it and returns plain Python values with the defaults filled in. Every problem is a
:class:`~picker.errors.ConfigError` that names the file, the dotted key and the value; an
unknown key or table is an error with a "did you mean" suggestion, so a typo never falls
back to a default silently. Rules between fields (a fiducial smaller than its block) stay
in each loader, which raises :func:`config_error` for them.

>>> SCHEMA = TableSchema({"gain": Num(gt=0), "steps": Int(ge=1, default=10)})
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

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from picker.config.fields import (
    REQUIRED,
    Bool,
    Field,
    Int,
    Num,
    Str,
    brief,
    config_error,
    did_you_mean,
    is_number,
)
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
    "TableSchema",
    "Tables",
    "brief",
    "config_error",
    "did_you_mean",
]


def _join(key: str, sub: str) -> str:
    return f"{key}.{sub}" if key else sub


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
            and all(is_number(x) for r in value for x in r)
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
        kinds = [o for o in self.options if isinstance(value, dict) == isinstance(o, TableSchema)]
        if len(kinds) == 1:
            raise errors[self.options.index(kinds[0])]
        raise self.fail(path, key, value)


class TableSchema(Field):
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
                if isinstance(f, TableSchema):
                    raise config_error(path, sub, f"missing [{sub}] table")
                if isinstance(f, Tables):
                    raise config_error(path, sub, f"missing [[{sub}]] entries")
                raise config_error(path, sub, "missing")
            elif isinstance(f, TableSchema) and isinstance(f.default, dict):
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
        table: TableSchema,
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
