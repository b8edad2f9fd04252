"""The run report on disk, written after every block, and resuming a run from it.

While a run goes, its report is rewritten atomically (:mod:`picker.fileio`) whenever a
block's outcome changes and when the run ends, so a run killed at any moment leaves a
report that can be read: the blocks so far, the run's context (backend, scene and its
SHA-256, seed, arm) and, on a simulated rig (sim or HIL), the simulated world's blocks
(pose, bin, held), because that world lives in the process and ends with it.

Resuming (:class:`ResumedPickAndPlace`, via :func:`picker.task.launch.resume_task`): the
blocks the report has placed are kept as placed, and their bins are looked into first (the
camera above each bin, the blocks counted in its footprint): a placed block the camera does
not see there is reported failed, the bin's next slot follows the larger count. Everything
else is re-surveyed as in a fresh run; blocks in bins are never picked. On a simulated rig
the world is first put back as the report left it (a block held at that moment dropped to
the table under the gripper, as opening the gripper would), so a later process continues
the same table; on the real arm the table itself persisted.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from picker.errors import ConfigError, PickerError, UnreachableError
from picker.fileio import atomic_write_text
from picker.geometry import make_T, rot_z
from picker.interfaces import Rig, WorldSource
from picker.sim.truth import Truth, dumps_truth
from picker.task.config import BinPlace
from picker.task.locate import locate, merge
from picker.task.machine import PickAndPlace
from picker.task.motion import UnsafeCommandError
from picker.task.report import OUTCOMES, BlockReport, RunReport
from picker.task.states import Event

#: The report file's format (``"format"`` key).
FORMAT = "picker-run-report/1"


@dataclass(frozen=True)
class RunContext:
    """What a report must share with the run that resumes it.

    Attributes:
        backend: ``sim``, ``hil`` or ``real``.
        scene: the scene file; ``scene_sha256`` its contents' hash.
        seed: the simulated world's seed (None on the real arm).
        arm: the arm description (or the real arm's servo map).
        truth: the truth the simulated hardware was built to: its file, or ``random``
            (drawn from ``seed``); None: the drawings. ``truth_sha256``: the hash of the
            file's contents, or of the drawn truth as a truth file writes it.
    """

    backend: str
    scene: str
    scene_sha256: str
    seed: int | None
    arm: str
    truth: str | None = None
    truth_sha256: str | None = None

    @staticmethod
    def of(
        backend: str,
        scene_path: str | Path,
        seed: int | None,
        arm: str,
        truth: Truth | None = None,
    ) -> RunContext:
        data = Path(scene_path).read_bytes()
        sha = hashlib.sha256(data).hexdigest()
        if truth is None:
            return RunContext(backend, str(scene_path), sha, seed, arm)
        if Path(truth.path).is_file():
            name, text = truth.path, Path(truth.path).read_bytes()
        else:  # drawn: the seed says which; the hash, that the draw is the same
            name, text = "random", dumps_truth(truth).encode()
        truth_sha = hashlib.sha256(text).hexdigest()
        return RunContext(backend, str(scene_path), sha, seed, arm, name, truth_sha)


def world_state(world) -> list[dict]:
    """The simulated blocks as JSON-ready data (id, class, 4x4 pose, bin, held)."""
    return [
        {"id": b.id, "class": b.label, "T": np.round(b.T_world_block, 9).tolist(),
         "in_bin": b.in_bin, "held": b.held}
        for b in world.blocks
    ]  # fmt: skip


def restore_world(world, state: list[dict], where: str) -> None:
    """Put the simulated world's blocks back as ``state`` has them; a held block is dropped
    to the table under where it was (into the bin there, if any).

    Raises:
        PickerError: the report's blocks are not this world's (another scene or seed).
    """
    ours = sorted((b.id, b.label) for b in world.blocks)
    theirs = sorted((int(s["id"]), str(s["class"])) for s in state)
    if ours != theirs:
        raise PickerError(f"{where}: its simulated blocks {theirs} are not this world's {ours}")
    by_id = {b.id: b for b in world.blocks}
    for s in state:
        b = by_id[int(s["id"])]
        b.T_world_block = np.array(s["T"], dtype=float).reshape(4, 4)
        b.in_bin, b.held = s["in_bin"], False
        if s["held"]:
            x, y = b.T_world_block[0, 3], b.T_world_block[1, 3]
            b.T_world_block = make_T(rot_z(b.yaw), [x, y, b.side])
            bin_ = world.bin_at(np.array([x, y]))
            b.in_bin = bin_.name if bin_ is not None else None


class ReportWriter:
    """The task's checkpoint: writes the report, its context and (sim) world atomically."""

    def __init__(self, path: str | Path, context: RunContext | None, rig: Rig) -> None:
        self.path = Path(path)
        self.context = context
        self.rig = rig
        self.resumed_from: str | None = None

    def __call__(self, report: RunReport) -> None:
        doc = {"format": FORMAT, "run": asdict(self.context) if self.context else None,
               "resumed_from": self.resumed_from, **report.to_json()}  # fmt: skip
        if isinstance(self.rig, WorldSource):
            doc["world"] = world_state(self.rig.world)
        atomic_write_text(self.path, json.dumps(doc, indent=1) + "\n")


@dataclass
class EarlierRun:
    """What :func:`load_run_report` read: the placed blocks, the context, the world."""

    path: Path
    placed: list[BlockReport]
    run: dict | None
    world: list[dict] | None
    state: str


def load_run_report(path: str | Path) -> EarlierRun:
    """Read a report that ``picker run`` wrote (``--report``), for ``--resume``.

    Raises:
        ConfigError: missing, not JSON, not a run report, or a field of the wrong kind
            (naming the file and the field).
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise ConfigError(path, "no such run report") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ConfigError(path, f"not a readable run report (damaged JSON: {e})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ConfigError(path, f"not a run report of picker run (format is not {FORMAT!r})")
    blocks = doc.get("blocks")
    if not isinstance(blocks, list):
        raise ConfigError(path, "expected a list", key="blocks")
    placed = [_block(path, i, b) for i, b in enumerate(blocks)]
    world = doc.get("world")
    if world is not None and not isinstance(world, list):
        raise ConfigError(path, "expected a list of blocks", key="world")
    run = doc.get("run")
    return EarlierRun(
        path, [b for b in placed if b.outcome == "placed"], run if isinstance(run, dict) else None,
        world, str(doc.get("state", "")),
    )  # fmt: skip


def _block(path: Path, i: int, b: object) -> BlockReport:
    key = f"blocks[{i}]"
    try:
        assert isinstance(b, dict)
        xy = tuple(float(v) for v in b["xy_m"])
        assert len(xy) == 2 and all(math.isfinite(v) for v in xy)
        out = BlockReport(str(b["name"]), str(b["class"]), str(b["bin"]), (xy[0], xy[1]))
        out.outcome = b["outcome"] if b["outcome"] in OUTCOMES else None
        out.reason = str(b.get("reason", ""))
        rms = b.get("final_rms_px")
        out.final_rms_px = None if rms is None else float(rms)
        for state, t in dict(b.get("phase_s", {})).items():
            out.phase_s[str(state)] = float(t)
    except (AssertionError, KeyError, TypeError, ValueError) as e:
        raise ConfigError(path, f"not a block of a run report ({e!r})", key=key) from None
    return out


def check_resumable(earlier: EarlierRun, context: RunContext | None) -> None:
    """A report resumes only a run of the same backend, scene (contents too), seed, arm
    and truth (contents too).

    Raises:
        PickerError: naming each field that differs, the report's value and this run's.
    """
    if context is None:
        return
    if earlier.run is None:
        raise PickerError(f"--resume {earlier.path}: the report does not say which run made it")
    ours = asdict(context)
    diff = [
        f"{k} {earlier.run.get(k)!r} (this run: {v!r})"
        for k, v in ours.items()
        if earlier.run.get(k) != v and not (k in _BY_CONTENT and _same(k, earlier.run, ours))
    ]
    if diff:
        raise PickerError(f"--resume {earlier.path}: made by another run: " + "; ".join(diff))


#: Files a report names that may move: the same contents under another path match.
_BY_CONTENT = ("scene", "truth")


def _same(key: str, theirs: dict, ours: dict) -> bool:
    """The same file under another path (a relative path from elsewhere): same contents."""
    return ours[key] is not None and theirs.get(f"{key}_sha256") == ours[f"{key}_sha256"]


class ResumedPickAndPlace(PickAndPlace):
    """The task continued: the earlier run's placed blocks kept (and checked in their bins
    on the way home, see the module docstring); takes :class:`PickAndPlace`'s arguments."""

    def __init__(self, *args, earlier: list[BlockReport], **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.report.blocks[:0] = earlier
        self._picked_before = tuple(earlier)  # first in the report's pick order
        for b in earlier:
            self._filled[b.bin] = self._filled.get(b.bin, 0) + 1
        self._to_verify = bool(earlier)

    def _home(self) -> Event:
        if self._to_verify:
            self._to_verify = False
            for bin_ in self.table.bins:
                self._verify(bin_)
        return super()._home()

    def _verify(self, bin_: BinPlace) -> None:
        placed = [b for b in self.report.blocks if b.outcome == "placed" and b.bin == bin_.name]
        if not placed:
            return
        seen = self._count_in(bin_)
        if seen is None:
            self.report.events.append(f"resume: {bin_.name} not reachable to look into")
            return
        if seen < len(placed):
            for b in placed[seen:]:
                b.outcome, b.failed_in = "failed", "HOME"
                b.reason = f"placed earlier, but not seen in {bin_.name} when resumed"
        self._filled[bin_.name] = max(seen, len(placed))
        self.report.events.append(
            f"resume: {bin_.name} holds {seen} block(s); the report placed {len(placed)} there"
        )

    def _count_in(self, bin_: BinPlace) -> int | None:
        """Blocks the camera sees in the bin's footprint, from above it; None if that view
        cannot be reached."""
        side = self.table.block_side
        try:
            q = self.mover.solve_camera_above(
                np.array(bin_.center), side + self.cfg.approach_height, self._q()
            )
            self.mover.move(q, f"above {bin_.name}")
        except (UnreachableError, UnsafeCommandError):
            return None
        frame = self._read()
        dets = [d for d in self.detector.detect(frame) if d.score >= self.cfg.detect_min_score]
        sightings = locate(
            dets, frame.image, self._q(), self.rig.model, self.rig.camera_model,
            self.fiducials, self.table.square_side, side,
        )  # fmt: skip
        return sum(bin_.contains(tuple(s.xy), side / 2) for s in merge(sightings, side))
