"""Where the project's data folders live, for an editable checkout and an installed wheel alike.

The top-level ``hardware/``, ``calibration/``, ``sim/`` and ``models/`` folders hold data.
In a checkout they sit next to the ``picker`` package; a wheel installs them under
``<prefix>/share/picker/`` (see ``[tool.setuptools.data-files]`` in pyproject.toml).
"""

from __future__ import annotations

import sys
from pathlib import Path

_DOMAINS = ("hardware", "calibration", "sim", "models")


def data_root() -> Path:
    """The folder that holds the data domains (``hardware/``, ``sim/``, ...)."""
    checkout = Path(__file__).resolve().parent.parent
    if (checkout / "hardware").is_dir():
        return checkout
    return Path(sys.prefix) / "share" / "picker"


def data_path(domain: str, *parts: str) -> Path:
    """Path of a shipped data file, e.g. ``data_path("hardware", "arm4.urdf")``."""
    if domain not in _DOMAINS:
        raise ValueError(f"unknown data domain {domain!r}; expected one of {_DOMAINS}")
    return data_root().joinpath(domain, *parts)


def resolve(path: str | Path, domain: str) -> Path:
    """A user path as given if it exists, else the same name inside a data domain."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    shipped = data_path(domain, *p.parts[1:] if p.parts and p.parts[0] == domain else p.parts)
    return shipped if shipped.exists() else p


def default_scene_path() -> Path:
    """The scene every command uses without ``--scene``: ``sim/default.toml``.

    Example:
        >>> default_scene_path().name
        'default.toml'
    """
    return data_path("sim", "default.toml")


def sim_camera_path() -> Path:
    """The simulated camera's calibration, ``calibration/sim_camera.yaml`` (load it with
    :func:`picker.camera.sim_camera`).

    Example:
        >>> sim_camera_path().name
        'sim_camera.yaml'
    """
    return data_path("calibration", "sim_camera.yaml")
