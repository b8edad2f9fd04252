"""A YAML loader for configuration files: no duplicate keys, numbers as OpenCV reads them.

PyYAML's SafeLoader follows YAML 1.1, where ``2e-3`` (no dot in the mantissa) is a string,
although ``cv2.FileStorage`` and YAML 1.2 read it as a number; and it lets a repeated key
silently win. :class:`StrictLoader` reads such numbers as floats and rejects a repeated
key with a ``ConstructorError`` that marks the line (callers turn it into a ConfigError).

>>> yaml.load("a: 2e-3\\nb: 1E+5\\nc: 0.5", Loader=StrictLoader)
{'a': 0.002, 'b': 100000.0, 'c': 0.5}
>>> yaml.load("a: 1\\na: 2", Loader=StrictLoader)
Traceback (most recent call last):
    ...
yaml.constructor.ConstructorError: while constructing a mapping
  in "<unicode string>", line 1, column 1:
    a: 1
    ^
duplicate key 'a' (first on line 1)
  in "<unicode string>", line 2, column 1:
    a: 2
    ^
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml
from yaml.constructor import ConstructorError

from picker.errors import ConfigError

__all__ = ["StrictLoader", "read_yaml", "yaml_problem"]

# Exponent forms YAML 1.1 leaves as strings: 2e-3, 1E5, -3e+2 (a dotted mantissa is a float).
_EXP_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$")


class StrictLoader(yaml.SafeLoader):
    """SafeLoader that reads ``2e-3`` as a float and rejects duplicate mapping keys."""

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, yaml.MappingNode):
            first: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    seen = key in first
                except TypeError:  # an unhashable key: SafeLoader reports it
                    continue
                if seen:
                    raise ConstructorError(
                        "while constructing a mapping",
                        node.start_mark,
                        f"duplicate key {key!r} (first on line {first[key] + 1})",
                        key_node.start_mark,
                    )
                first[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)  # type: ignore[arg-type]


StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _EXP_FLOAT, list("-+0123456789."))


def yaml_problem(e: yaml.YAMLError) -> str:
    """``"not valid YAML at line 3, column 1: duplicate key 'a' ..."``: a YAML error as one line."""
    mark = getattr(e, "problem_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
    problem = getattr(e, "problem", None) or str(e).splitlines()[0]
    return f"not valid YAML{where}: {problem}"


def read_text(path: Path, folder: str = "is a folder, not a file") -> str:
    """A configuration file's text (UTF-8).

    Raises:
        ConfigError: missing, a folder (``folder`` says so), not UTF-8 or unreadable.
    """
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(path, "file not found") from None
    except IsADirectoryError:
        raise ConfigError(path, folder) from None
    except UnicodeDecodeError as e:
        raise ConfigError(path, f"not a text (UTF-8) file: {e.reason}") from None
    except OSError as e:
        raise ConfigError(path, f"cannot read: {e.strerror or e}") from None


def read_yaml(path: str | Path, loader: type[StrictLoader] = StrictLoader) -> Any:
    """The parsed document of a YAML file (read with ``loader``).

    Raises:
        ConfigError: the file is missing, unreadable, not UTF-8 or not valid YAML
            (a repeated key included), naming the file and the line.
    """
    path = Path(path)
    text = read_text(path)
    try:
        return yaml.load(text, Loader=loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        raise ConfigError(path, yaml_problem(e)) from None
