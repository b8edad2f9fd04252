"""One validated reader for every configuration file kind.

Each file kind declares its fields with :mod:`picker.config.schema`; :func:`load_toml`
reads a TOML file and checks it against the declaration. YAML files (camera calibration)
are read with :func:`picker.config.yamlfile.read_yaml`, which rejects duplicate keys.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from picker.config.schema import (
    REQUIRED,
    Anything,
    Bool,
    Color,
    Field,
    Int,
    Matrix,
    Num,
    OneOf,
    Pair,
    Seq,
    Str,
    Tables,
    TableSchema,
    brief,
    config_error,
    did_you_mean,
)
from picker.tomlfile import read_toml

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
    "load_toml",
]


def load_toml(path: str | Path, schema: TableSchema, what: str = "file") -> dict[str, Any]:
    """Read the TOML file at ``path`` and check it against ``schema``.

    Args:
        path: the file.
        schema: the declaration of the whole document.
        what: what the file is, for "not found" messages ("scene file", ...).

    Returns:
        The checked values, defaults filled in (nested dicts, tuples, floats).

    Raises:
        ConfigError: the file is missing or not TOML, or a key is missing, unknown or bad;
            the message names the file, the key and the value.
    """
    return schema.check(read_toml(path, what), path)
