"""Reading TOML configuration files with errors that name the file."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from picker.errors import ConfigError


def read_toml(path: str | Path, what: str = "file") -> dict[str, Any]:
    """The parsed document of a TOML file.

    Args:
        path: the file.
        what: what the file is, for the error message ("scene file", ...).

    Raises:
        ConfigError: the file is missing, not text, or not valid TOML.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(
            path, f"{what} not found" if not path.exists() else f"{what} is not a file"
        )
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as e:
        raise ConfigError(path, f"not a text (UTF-8) file: {e.reason}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(path, f"not valid TOML: {e}") from None
