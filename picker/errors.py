"""Typed exceptions raised by the library; only the CLI turns them into messages."""

from __future__ import annotations


class PickerError(Exception):
    """Base class of every error the library raises on purpose."""


class ConfigError(PickerError):
    """A configuration or data file is missing, malformed or inconsistent.

    The message names the file, the key (where there is one) and the problem.
    """

    def __init__(self, path: object, problem: str, key: str | None = None) -> None:
        self.path = str(path)
        self.key = key
        self.problem = problem
        where = f"{self.path}: {key}" if key else self.path
        super().__init__(f"{where}: {problem}")


class UnreachableError(PickerError):
    """Inverse kinematics could not reach the target within tolerance."""

    def __init__(self, message: str, *, residual: float, q: object) -> None:
        self.residual = residual
        self.q = q
        super().__init__(message)
