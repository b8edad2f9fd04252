"""The bring-up's state file (``bringup.json`` in the rig folder): what each step found.

One JSON object, rewritten atomically (:mod:`picker.fileio`) before and after every step, so
an interrupted bring-up leaves the step it was in marked ``running`` and every finished step
with its result::

    {"version": 1,
     "setup": {"backend": "sim", "truth": "truth.toml", "seed": 3, ...},
     "steps": {"joints": {"status": "pass", "figure": "...", "advice": "", "data": {...}}}}

``setup`` is what the bring-up was started with; ``--resume`` keeps it and refuses other
flags. A file that is not such an object is refused naming the file and key.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from picker.errors import ConfigError, PickerError
from picker.fileio import atomic_write_text

__all__ = ["STATE_FILE", "BringupError", "BringupState", "StepResult", "load_state"]

#: The state file's name in the rig folder.
STATE_FILE = "bringup.json"
VERSION = 1
STATUSES = ("pass", "fail", "running")


class BringupError(PickerError):
    """A bring-up request that cannot go on (the message says what to do)."""


@dataclass
class StepResult:
    """What one step found.

    Attributes:
        status: ``pass``, ``fail`` or ``running`` (started, never finished).
        figure: the step's measure against its threshold, one line.
        advice: one line on what to do when it failed ("" when it passed).
        data: the step's numbers (JSON-ready), for later steps and the benchmark.
        rig_s: how long it took on the rig's clock [s].
    """

    status: str
    figure: str = ""
    advice: str = ""
    data: dict = field(default_factory=dict)
    rig_s: float = 0.0

    @property
    def passed(self) -> bool:
        return self.status == "pass"


@dataclass
class BringupState:
    """The state file's contents; ``steps`` in the order they ran."""

    path: Path
    setup: dict = field(default_factory=dict)
    steps: dict[str, StepResult] = field(default_factory=dict)

    def save(self) -> None:
        """Write atomically (a crash leaves the previous file or this one, never half)."""
        doc = {
            "version": VERSION,
            "setup": self.setup,
            "steps": {k: asdict(v) for k, v in self.steps.items()},
        }
        atomic_write_text(self.path, json.dumps(doc, indent=1) + "\n")

    def passed(self, step: str) -> bool:
        r = self.steps.get(step)
        return r is not None and r.passed


def _bad(path: Path, key: str, problem: str) -> ConfigError:
    return ConfigError(path, f"{problem} (a bring-up state file; delete it to start over)", key=key)


def load_state(path: str | Path, known_steps: tuple[str, ...]) -> BringupState:
    """Read a state file, checking every key.

    Raises:
        ConfigError: not JSON, another version, an unknown step or status, a bad field.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(path, f"cannot be read: {e}") from None
    except json.JSONDecodeError as e:
        raise _bad(path, "", f"not JSON: {e.msg} at line {e.lineno}") from None
    if not isinstance(doc, dict):
        raise _bad(path, "", f"expected a JSON object, got {type(doc).__name__}")
    if doc.get("version") != VERSION:
        raise _bad(path, "version", f"{doc.get('version')!r}, expected {VERSION}")
    setup, steps = doc.get("setup"), doc.get("steps")
    if not isinstance(setup, dict):
        raise _bad(path, "setup", f"expected a table, got {setup!r}")
    if not isinstance(steps, dict):
        raise _bad(path, "steps", f"expected a table, got {steps!r}")
    out = BringupState(path, setup)
    for name, raw in steps.items():
        key = f"steps.{name}"
        if name not in known_steps:
            raise _bad(path, key, f"unknown step; steps are {', '.join(known_steps)}")
        if not isinstance(raw, dict) or raw.get("status") not in STATUSES:
            got = raw.get("status") if isinstance(raw, dict) else raw
            raise _bad(path, f"{key}.status", f"{got!r}, expected one of {', '.join(STATUSES)}")
        try:
            out.steps[name] = StepResult(**raw)
        except TypeError as e:
            raise _bad(path, key, str(e)) from None
        if not isinstance(out.steps[name].data, dict):
            raise _bad(path, f"{key}.data", "expected a table")
    return out
