"""Scalar configuration fields (numbers, strings, booleans) and the shared helpers.

The containers (lists, pairs, tables) are in :mod:`picker.config.schema`, which re-exports
everything here.
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Any

from picker.errors import ConfigError

__all__ = [
    "REQUIRED",
    "Bool",
    "Field",
    "Int",
    "Num",
    "Str",
    "brief",
    "config_error",
    "did_you_mean",
    "is_number",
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


def is_number(v: Any) -> bool:
    """A number and not a bool (TOML's true is no number)."""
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
        elif not is_number(value):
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
