"""The rig folder a bring-up fills: its setup, the files each step writes, its rig file.

Files in the folder (``rigs/NAME/``):

- ``bringup.json``: the state (:mod:`picker.bringup.state`); ``bringup.log``: the run;
- ``truth.toml``: sim/HIL only, the simulated hardware's truth (a copy of ``--truth``, or
  the one drawn by ``--truth random --seed S``); the controller never reads it;
- ``servo_map.toml`` (joints), ``camera.yaml`` (intrinsics), ``camera_mount.yaml``
  (hand-eye): the controller's calibrated files;
- ``rig.toml``: rewritten after every step to name what is calibrated so far;
- ``rig_aiming.toml``: the real arm only, while its lens is not calibrated: the rig file
  with the drawn lens (``calibration/sim_camera.yaml``) as a guess, which the intrinsics
  step aims the camera with. ``rig.toml`` never names the guess, so ``picker run --rig``
  refuses the real rig until the lens is calibrated.

On sim/HIL the truth is written against the *drawn* servo map (``hardware/arm4.toml``);
once ``servo_map.toml`` is calibrated the rig file names the drawing as ``sim.drawing``,
so the simulated hardware stays the same arm while the controller uses the new map.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from pathlib import Path

from picker.bringup.state import BringupError
from picker.dynamixel.servo_map import ServoMap, load_servo_map
from picker.fileio import atomic_write_text
from picker.interfaces import Camera
from picker.paths import sim_camera_path
from picker.rigs.spec import RigSpec, load_rig_spec
from picker.sim.truth import Truth, load_truth

__all__ = ["FILES", "Setup", "rig_file_text", "write_rig_file"]

#: What each step writes into the folder.
FILES = {
    "rig": "rig.toml",
    "truth": "truth.toml",
    "servo_map": "servo_map.toml",
    "intrinsics": "camera.yaml",
    "mount": "camera_mount.yaml",
    "log": "bringup.log",
    "aiming": "rig_aiming.toml",
}


@dataclass
class Setup:
    """What a bring-up was started with (kept in the state file's ``setup``).

    Attributes:
        folder: the rig folder.
        backend: ``sim``, ``hil`` or ``real``.
        drawing: the drawn servo map (the arm as designed).
        scene: the scene (table, bins) the first pick runs on.
        seed: the simulated world's seed.
        detector: the rig's detector (``truth``: the simulator's ground truth).
        port, camera: the real arm's serial port and camera device.
        has_truth: sim/HIL: ``truth.toml`` is in the folder.
        log: where progress lines go (besides ``bringup.log``).
        ask: the real arm: shows the person an instruction and waits for Enter (None:
            ``input``; ``--yes``: the progress log, which does not wait).
        open_camera: the real arm: opens its camera from the device (None: the USB camera,
            :class:`~picker.hardware.opencv_camera.OpenCVCamera`; tests: a mock of it).
        board_laid: the person has confirmed the board at its mark in this run.
    """

    folder: Path
    backend: str
    drawing: Path
    scene: Path
    seed: int = 0
    detector: str = "truth"
    port: str | None = None
    camera: str | None = None
    has_truth: bool = False
    log: Callable[[str], None] = field(default=print, repr=False)
    ask: Callable[[str], object] | None = field(default=None, repr=False)
    open_camera: Callable[[str], Camera] | None = field(default=None, repr=False)
    board_laid: bool = field(default=False, repr=False)

    def path(self, what: str) -> Path:
        return self.folder / FILES[what]

    def confirm(self, text: str) -> None:
        """Ask the person to do ``text`` and wait for Enter (``ask``); logged to
        ``bringup.log`` (the prompt itself is shown even with ``--quiet``)."""
        self._append_log(text)
        (self.ask or input)(f"{text}; then press Enter ")

    def say(self, line: str) -> None:
        """One progress line: to ``log`` and appended to ``bringup.log``."""
        self.log(line)
        self._append_log(line)

    def _append_log(self, line: str) -> None:
        with open(self.path("log"), "a", encoding="utf-8") as f:
            f.write(line + "\n")

    def drawing_map(self) -> ServoMap:
        return load_servo_map(self.drawing)

    def truth(self) -> Truth | None:
        """The simulated hardware's truth (None: the real arm, or the drawings)."""
        return load_truth(self.path("truth")) if self.has_truth else None

    def to_json(self) -> dict:
        rel = self._rel
        return {
            "backend": self.backend, "drawing": rel(self.drawing), "scene": rel(self.scene),
            "seed": self.seed,
            "detector": self.detector if self.detector == "truth" else rel(Path(self.detector)),
            "port": self.port,
            "camera": self.camera, "truth": FILES["truth"] if self.has_truth else None,
        }  # fmt: skip

    @classmethod
    def from_json(cls, folder: Path, doc: dict, log: Callable[[str], None]) -> Setup:
        """The setup a state file records (paths relative to ``folder``).

        Raises:
            BringupError: a key is missing or a file it names is gone.
        """
        try:
            s = cls(
                folder, doc["backend"], _abs(folder, doc["drawing"]), _abs(folder, doc["scene"]),
                int(doc["seed"]), _detector(folder, str(doc["detector"])), doc.get("port"),
                doc.get("camera"), doc.get("truth") is not None, log,
            )  # fmt: skip
        except (KeyError, TypeError, ValueError) as e:
            raise BringupError(f"{folder / 'bringup.json'}: setup: bad or missing {e}") from None
        for p in (s.drawing, s.scene) + ((s.path("truth"),) if s.has_truth else ()):
            if not p.is_file():
                raise BringupError(f"{folder / 'bringup.json'}: setup names {p}: no such file")
        return s

    def _rel(self, p: Path) -> str:
        return os.path.relpath(Path(p).resolve(), self.folder.resolve())

    def rig_spec(self, *, lens_guess: bool = False) -> RigSpec:
        """The rig file as written so far, read back (every named file checked).

        Args:
            lens_guess: the real arm whose rig file names no intrinsics yet: the rig file
                with the drawn lens in their place, written as ``rig_aiming.toml`` (to aim
                the camera with before the lens is calibrated).
        """
        path = self.path("rig")
        if lens_guess and self.backend == "real":
            text = path.read_text(encoding="utf-8")
            if not any(line.startswith("intrinsics =") for line in text.splitlines()):
                guess = f'intrinsics = "{self._rel(sim_camera_path())}"   # the drawn lens: a guess'
                text = text.replace("[camera]\n", f"[camera]\n{guess}\n", 1)
                path = self.path("aiming")
                atomic_write_text(path, text)
        return load_rig_spec(path)


def _detector(folder: Path, det: str) -> str:
    return det if det == "truth" else str(_abs(folder, det))


def _abs(folder: Path, rel: str) -> Path:
    return Path(os.path.normpath(folder / rel))


def rig_file_text(setup: Setup, done: Collection[str]) -> str:
    """``rig.toml`` naming the calibrated files of the steps in ``done``."""
    s, rel = setup, setup._rel
    sm = load_servo_map(s.drawing)
    calibrated = "joints" in done and s.path("servo_map").is_file()
    lines = [
        "# Written by picker bringup: this rig as brought up so far (steps passed: "
        f"{', '.join(done) or 'none'}).",
        "# Every path is relative to this file's folder. `picker run --rig <this file>`.",
        "",
        f'backend = "{s.backend}"',
        "",
        "[arm]",
        f'servo_map = "{FILES["servo_map"] if calibrated else rel(s.drawing)}"',
        f"baud = {sm.joints[0].baud}",
    ]
    if s.port is not None:
        lines.append(f"port = {_q(s.port)}")
    lines += ["", "[camera]"]
    if s.camera is not None:
        lines.append(f"device = {_q(s.camera)}")
    if "intrinsics" in done and s.path("intrinsics").is_file():
        lines.append(f'intrinsics = "{FILES["intrinsics"]}"')
    elif s.backend != "real":
        lines.append(f'intrinsics = "{rel(sim_camera_path())}"   # the nominal lens')
    if "hand-eye" in done and s.path("mount").is_file():
        lines.append(f'mount = "{FILES["mount"]}"')
    det = s.detector if s.detector == "truth" else rel(Path(s.detector))
    lines += ["", "[task]", f'scene = "{rel(s.scene)}"', f"detector = {_q(det)}"]
    if s.backend != "real" and s.has_truth:
        lines += ["", "[sim]", f'truth = "{FILES["truth"]}"   # the simulated hardware']
        if calibrated:
            lines.append(f'drawing = "{rel(s.drawing)}"   # the servo map the truth is of')
    return "\n".join(lines) + "\n"


def _q(v: str) -> str:
    return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'


def write_rig_file(setup: Setup, done: Collection[str]) -> Path:
    """Write ``rig.toml`` atomically and read it back (a bad entry is an error now).

    Raises:
        BringupError: the written rig file does not load (names the entry).
    """
    path = setup.path("rig")
    atomic_write_text(path, rig_file_text(setup, done))
    if setup.backend == "real" and "intrinsics" not in done:
        return path  # the real arm's rig file is whole only once its lens is calibrated
    try:
        setup.rig_spec()
    except Exception as e:  # noqa: BLE001 (a bug here must name the file, not trace back)
        raise BringupError(f"{path}: the rig file bring-up wrote does not load: {e}") from None
    return path
