"""picker.config: declared fields, their conversions and their messages."""

from __future__ import annotations

import math
from typing import Any

import pytest

from picker.config import (
    Bool,
    Color,
    Int,
    Matrix,
    Num,
    OneOf,
    Pair,
    Seq,
    Str,
    Tables,
    TableSchema,
    did_you_mean,
)
from picker.config.schema import Field
from picker.errors import ConfigError


def _error(field: Field, value: Any, key: str = "k") -> ConfigError:
    with pytest.raises(ConfigError) as e:
        field.check(value, "f.toml", key)
    assert e.value.path == "f.toml" and e.value.key == key
    return e.value


@pytest.mark.parametrize(
    ("field", "value", "problem"),
    [
        (Num(), math.nan, "expected a finite number, got nan"),
        (Num(), -math.inf, "expected a finite number, got -inf"),
        (Num(), True, "expected a number, got True"),
        (Num(), "1", "expected a number, got '1'"),
        (Num(gt=0), 0, "must be positive, got 0"),
        (Num(ge=0), -1e-9, "must be >= 0, got -1e-09"),
        (Num(ge=0, le=1), 1.5, "must be in [0, 1], got 1.5"),
        (Num(gt=0, lt=1), 1, "must be in (0, 1), got 1"),
        (Num(choices=(1.0, 2.0)), 3.0, "expected one of 1, 2, got 3.0"),
        (Int(), 3.0, "expected an integer, got 3.0"),
        (Int(), False, "expected an integer, got False"),
        (Int(ge=1), 0, "must be >= 1, got 0"),
        (Bool(), 1, "expected true or false, got 1"),
        (Str(), "", "expected a non-empty string, got ''"),
        (Str(choices=("hold", "disable")), "hodl", "did you mean 'hold'?"),
        (Pair(), [2, 1], "expected [min, max] with min <= max"),
        (Pair(strict=True), [1, 1], "with min < max"),
        (Pair(), [1, 2, 3], "got [1, 2, 3]"),
        (Pair(Num(ge=0)), [-1, 2], "must be >= 0, got -1 (element 0 of [-1, 2])"),
        (Seq(Int(), unique=True), [1, 1], "expected no value twice"),
        (Color(), [0, 0, 256], "must be in [0, 255], got 256"),
        (Matrix(2, 2), [[1, 2]], "expected a 2 x 2 array of numbers"),
        (Matrix(None, 2), [[1, math.inf]], "expected finite numbers"),
    ],
)
def test_field_rejects_with_the_value(field: Field, value: Any, problem: str) -> None:
    assert problem in _error(field, value).problem


@pytest.mark.parametrize(
    ("field", "value", "out"),
    [
        (Num(), 2, 2.0),
        (Int(), 7, 7),
        (Pair(ordered=False), [2, 1], (2.0, 1.0)),
        (Seq(Str(), min_len=1), ["a"], ("a",)),
        (Color(), [1, 2, 3], (1, 2, 3)),
        (Matrix(None, 2), [[1, 2], [3, 4]], ((1.0, 2.0), (3.0, 4.0))),
        (OneOf(Int(), Pair(Int())), [3, 5], (3, 5)),
    ],
)
def test_field_converts(field: Field, value: Any, out: Any) -> None:
    got = field.check(value, "f.toml", "k")
    assert got == out and type(got) is type(out)


SCHEMA = TableSchema(
    {
        "arm": TableSchema({"name": Str(), "on_stop": Str(default="hold")}),
        "law": TableSchema(
            {"gain": OneOf(Num(gt=0), TableSchema({"lambda0": Num(gt=0)}), default=1.0)}, default={}
        ),
        "joint": Tables(
            TableSchema({"name": Str(), "id": Int(ge=0)}),
            min_len=1,
            label=lambda key, i, raw: f"{key}[{i}][{raw.get('name')}]",
        ),
    }
)
GOOD = {"arm": {"name": "a"}, "joint": [{"name": "waist", "id": 1}]}


def test_table_fills_defaults() -> None:
    doc = SCHEMA.check({**GOOD, "law": {"gain": 2}}, "f.toml")
    assert doc == {
        "arm": {"name": "a", "on_stop": "hold"},
        "law": {"gain": 2.0},
        "joint": ({"name": "waist", "id": 1},),
    }


@pytest.mark.parametrize(
    ("doc", "key", "problem"),
    [
        ({**GOOD, "arm": {"name": "a", "onstop": "hold"}}, "arm.onstop", "did you mean 'on_stop'"),
        ({**GOOD, "jiont": [{}]}, "jiont", "unknown key (did you mean 'joint'?)"),
        ({**GOOD, "lw": {}}, "lw", "unknown table (did you mean 'law'?)"),
        ({"joint": GOOD["joint"]}, "arm", "missing [arm] table"),
        ({"arm": {"name": "a"}}, "joint", "missing [[joint]] entries"),
        ({**GOOD, "joint": [1, 2]}, "joint", "expected an array of tables [[joint]]"),
        ({**GOOD, "joint": []}, "joint", "at least 1"),
        ({**GOOD, "joint": [{"name": "waist"}]}, "joint[0][waist].id", "missing"),
        ({**GOOD, "arm": "a"}, "arm", "expected a table [arm], got 'a'"),
        ({**GOOD, "law": {"gain": -1}}, "law.gain", "must be positive, got -1"),
        ({**GOOD, "law": {"gain": {"lambda": 1}}}, "law.gain.lambda", "did you mean 'lambda0'"),
    ],
)
def test_table_errors_name_the_key(doc: dict[str, Any], key: str, problem: str) -> None:
    with pytest.raises(ConfigError) as e:
        SCHEMA.check(doc, "f.toml")
    assert e.value.key == key and problem in e.value.problem, str(e.value)
    assert str(e.value).startswith(f"f.toml: {key}: ")


def test_did_you_mean_only_when_close() -> None:
    assert did_you_mean("sidee", ["side", "count"]) == " (did you mean 'side'?)"
    assert did_you_mean("zzz", ["side", "count"]) == ""


def test_one_name_per_table() -> None:
    """The schema of a TOML table is TableSchema; Table is only the task's view of the
    table (picker.task.config.Table), so the two never meet under one name."""
    import picker.config
    import picker.config.schema

    assert not hasattr(picker.config, "Table") and not hasattr(picker.config.schema, "Table")
    from picker.task.config import Table

    assert not issubclass(Table, Field)
