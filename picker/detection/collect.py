"""Frames the arm labels itself: each frame's blocks boxed from their own fiducial squares
(:mod:`picker.detection.self_label`), named by ``--class`` or a layout file, written as a
COCO set the data-set loader reads (``OUT/images/NNNNNN.png``, ``OUT/annotations.json``).

The arm's moves are the caller's (``picker detector collect`` plans survey and approach
poses with the task's own planners): this module takes the frames as they come,
:class:`Shot` by :class:`Shot`. ``annotations.json`` is rewritten (atomically) after
every frame, so a run stopped at any point leaves a readable set with
``info.interrupted`` set. On a simulated rig each shot carries the renderer's ground
truth and :class:`TruthCheck` scores the labels against it.

Layout file (TOML; xy in the table's frame [m], the nearest spot within a block side of a
square names its class; a square near no spot is left unlabelled and counted)::

    [[spot]]
    xy = [0.20, 0.05]
    class = "cat"
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from picker.camera import CameraModel
from picker.detection.coco import read_coco, write_coco
from picker.detection.config import Randomisation
from picker.detection.data import Annotation, ImageRecord, LabelledSet
from picker.detection.detection import box_iou
from picker.detection.self_label import BlockShape, SelfLabel, label_squares, outline_at
from picker.errors import ConfigError, OutputError
from picker.fiducials import FiducialConfig
from picker.fileio import atomic_write_bytes, check_folder
from picker.tomlfile import read_toml

__all__ = ["Labeller", "Shot", "Spot", "TruthCheck", "Writer", "collect", "load_layout"]


@dataclass(frozen=True)
class Spot:
    """A place on the table [m] and the class of the block a person put there."""

    xy: tuple[float, float]
    label: str


def load_layout(path: str | Path, classes: Sequence[str]) -> list[Spot]:
    """The spots of a layout file (module docstring), each class one of ``classes``.

    Raises:
        ConfigError: unreadable TOML, no ``[[spot]]``, a spot without a finite ``xy`` pair
            or with a class not in ``classes`` (naming file, ``spot[i].field`` and value).
    """
    doc = read_toml(path, "layout file")
    spots = doc.get("spot")
    if not isinstance(spots, list) or not spots:
        raise ConfigError(path, "expected one or more [[spot]] tables (xy, class)", key="spot")
    out = []
    for i, s in enumerate(spots):
        key = f"spot[{i}]"
        if not isinstance(s, dict):
            raise ConfigError(path, f"expected a table, got {s!r:.40}", key=key)
        unknown = sorted(set(s) - {"xy", "class"})
        if unknown:
            raise ConfigError(path, f"unknown key(s) {unknown} (xy, class)", key=key)
        xy = s.get("xy")
        if not (
            isinstance(xy, list)
            and len(xy) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in xy)
            and all(math.isfinite(v) for v in xy)
        ):
            raise ConfigError(path, f"expected [x, y] in metres, got {xy!r:.40}", key=f"{key}.xy")
        label = s.get("class")
        if label not in classes:
            raise ConfigError(
                path, f"{label!r:.40} is not a class of the scene {list(classes)}", f"{key}.class"
            )
        out.append(Spot((float(xy[0]), float(xy[1])), str(label)))
    return out


@dataclass
class Shot:
    """One frame as the arm took it.

    Attributes:
        image: BGR uint8 at the camera model's size.
        T_world_camera: the camera's pose from the joint readings (controller's model).
        what: "survey" or "approach", for the progress lines.
        truth: the simulated camera's ground truth of this frame (None on real hardware).
    """

    image: np.ndarray
    T_world_camera: np.ndarray
    what: str
    truth: Any = None


@dataclass
class Labeller:
    """Boxes and classes of a frame's blocks (one class for all, or a layout's spots)."""

    camera: CameraModel
    shape: BlockShape
    fiducials: FiducialConfig
    rand: Randomisation
    label: str | None = None
    spots: list[Spot] = field(default_factory=list)
    unlabelled: int = 0
    #: table positions [m] of the blocks seen so far, for the approach views
    seen: list[np.ndarray] = field(default_factory=list)
    #: ``T_world_block`` and class of each named block seen whole in some frame
    known: list[tuple[np.ndarray, str]] = field(default_factory=list)

    def name(self, xy: np.ndarray) -> str | None:
        """The class of a block at ``xy`` [m]: ``label``, or the nearest spot's within a side."""
        if self.label is not None:
            return self.label
        best = min(self.spots, key=lambda s: math.dist(s.xy, xy), default=None)
        if best is None or math.dist(best.xy, xy) > self.shape.side:
            return None
        return best.label

    def __call__(self, shot: Shot) -> list[SelfLabel]:
        """The frame's blocks labelled from their own squares (unnamed ones counted)."""
        out = []
        for lab in label_squares(shot.image, self.camera, self.shape, self.fiducials, self.rand):
            T = shot.T_world_camera @ lab.T_camera_block
            xy = T[:2, 3]
            new = all(np.linalg.norm(xy - p) > self.shape.side for p in self.seen)
            if new:
                self.seen.append(xy.copy())
            lab.label = self.name(xy)
            if lab.label is None:
                self.unlabelled += 1
                continue
            if new:
                self.known.append((T, lab.label))
            out.append(lab)
        return out

    def elsewhere(self, T_world_camera: np.ndarray, own: list[SelfLabel]) -> list[SelfLabel]:
        """iscrowd boxes of the known blocks in this frame whose square was not found in it
        (cut by the border, hidden): their pose from the frame they were seen whole in,
        through the arm's joint readings. Without them a block in view but unboxed would
        train as background and its detection count as a false positive."""
        T_camera_world = np.linalg.inv(T_world_camera)
        mine = [(T_world_camera @ lab.T_camera_block)[:2, 3] for lab in own]
        out = []
        for T_wb, label in self.known:
            if any(np.linalg.norm(T_wb[:2, 3] - p) <= self.shape.side for p in mine):
                continue
            lab = outline_at(T_camera_world @ T_wb, self.camera, self.shape)
            if lab is not None:
                lab.label, lab.ignore = label, True
                out.append(lab)
        return out


def _whole(b: Any, w: int, h: int, border: float = 2.0) -> bool:
    x0, y0, x1, y1 = b.box_px
    inside = x0 >= border and y0 >= border and x1 <= w - 1 - border and y1 <= h - 1 - border
    return inside and bool(np.all(b.fiducials_visible))


@dataclass
class TruthCheck:
    """The labels against the simulator's truth. A block is *truly visible* when its
    outline is whole in the frame (box off the border) and its four fiducials unhidden:
    a square can be found (a fiducial cut by the border is not); a label matches the
    unmatched truth box it overlaps most (IoU >= 0.5), else it is a false label."""

    ious: list[float] = field(default_factory=list)
    correct: int = 0
    visible: int = 0
    visible_iou90: int = 0
    false_labels: int = 0
    elsewhere_ious: list[float] = field(default_factory=list)

    def add(self, labels: list[SelfLabel], truth: Any, truth_size: tuple[int, int]) -> None:
        blocks = [b for b in truth.in_view() if not b.held]
        taken: set[int] = set()
        for lab in labels:
            scored = [
                (box_iou(lab.box, b.box_px), k) for k, b in enumerate(blocks) if k not in taken
            ]
            iou, k = max(scored, default=(0.0, -1))
            if iou < 0.5:
                self.false_labels += 1
                continue
            taken.add(k)
            self.ious.append(iou)
            self.correct += int(lab.label == blocks[k].label)
            self.visible_iou90 += int(iou >= 0.9 and _whole(blocks[k], *truth_size))
        self.visible += sum(1 for b in blocks if _whole(b, *truth_size))

    def add_elsewhere(self, boxes: list[SelfLabel], truth: Any) -> None:
        """The iscrowd boxes of blocks known from other frames: each one's best IoU with
        the truth (the renderer gives no box to a block with a corner past the lens
        model's fold: those are left out)."""
        for lab in boxes:
            self.elsewhere_ious.append(
                max((box_iou(lab.box, b.box_px) for b in truth.in_view()), default=0.0)
            )

    def summary(self) -> dict[str, Any]:
        ious = np.array(self.ious)
        n = len(ious)
        hit = [v for v in self.elsewhere_ious if v >= 0.5]
        return {
            "truth_visible": self.visible,
            "matched": n,
            "iou_median": round(float(np.median(ious)), 4) if n else None,
            "iou_min": round(float(ious.min()), 4) if n else None,
            # share of the truly visible blocks labelled with IoU >= 0.9
            "visible_iou90": round(self.visible_iou90 / self.visible, 4) if self.visible else None,
            "class_accuracy": round(self.correct / n, 4) if n else None,
            "false_labels": self.false_labels,
            # elsewhere boxes that overlap a truth box (IoU >= 0.5): their median IoU
            "elsewhere_iou_median": round(float(np.median(hit)), 4) if len(hit) else None,
        }


class Writer:
    """``OUT/images/NNNNNN.png`` and ``OUT/annotations.json``, rewritten after each frame.

    Raises:
        OutputError: ``out`` is a file or not writable; or holds files, unless it holds a
            set (``annotations.json``) and ``append`` is given (its frames are kept, its
            classes must be the scene's).
    """

    def __init__(self, out: str | Path, classes: Sequence[str], append: bool, info: dict) -> None:
        self.out = check_folder(out, what="--out")
        self.info = dict(info)
        self.data = LabelledSet(tuple(classes), [])
        ann = self.out / "annotations.json"
        old = sorted(self.out.iterdir()) if self.out.is_dir() else []
        if ann.is_file() and append:
            prev = read_coco(ann)
            extra = [c for c in prev.classes if c not in classes]
            if extra:
                raise OutputError(f"--out {out}: its set has classes {extra} not in the scene")
            self.data.images = prev.images
        elif old:
            hint = "give --append to add to its set" if ann.is_file() else "use a new folder"
            raise OutputError(f"--out {out}: folder is not empty ({old[0].name}, ...); {hint}")
        self.next = len(self.data.images)
        self.frames: list[tuple[ImageRecord, np.ndarray, list[SelfLabel]]] = []

    def add(self, image: np.ndarray, labels: list[SelfLabel], T_world_camera: np.ndarray) -> Path:
        """Write one frame's image and keep its labels (written by :meth:`save`)."""
        while (path := self.out / "images" / f"{self.next:06d}.png").exists():
            self.next += 1
        ok, buf = cv2.imencode(".png", image)
        if not ok:
            raise OutputError(f"{path}: PNG encoding failed")
        atomic_write_bytes(path, buf.tobytes())
        h, w = image.shape[:2]
        rec = ImageRecord(path, w, h, [Annotation(a.box, str(a.label), a.ignore) for a in labels])
        self.data.images.append(rec)
        self.frames.append((rec, T_world_camera, labels))
        self.next += 1
        return path

    def save(self, interrupted: bool, elsewhere: Any = None) -> int:
        """Rewrite ``annotations.json`` (atomically): each frame's own labels, and with
        ``elsewhere`` (:meth:`Labeller.elsewhere`) the iscrowd boxes of the blocks known
        from other frames. Returns how many of those it wrote."""
        extra = 0
        for rec, T, labels in self.frames:
            more = elsewhere(T, labels) if elsewhere is not None else []
            extra += len(more)
            rec.annotations = [Annotation(a.box, str(a.label), a.ignore) for a in labels + more]
        info = {**self.info, "interrupted": interrupted}
        write_coco(self.out / "annotations.json", self.data, info)
        return extra


def collect(
    shots: Iterable[Shot],
    labeller: Labeller,
    writer: Writer,
    check: TruthCheck | None = None,
    say: Any = None,
) -> dict[str, Any]:
    """Label and write every shot; the set is saved whole however the loop ends.

    Args:
        shots: the frames, as the arm takes them (the caller stops after N).
        say: a progress callback taking one line (stderr in the CLI), or None.

    Returns:
        ``frames``, ``labels`` (boxes written), ``ignored`` (of those, iscrowd),
        ``unlabelled`` (squares no class was named for), ``elsewhere`` (iscrowd boxes of
        blocks known from other frames, not counted in ``labels``), ``out``; on a
        simulated rig the :meth:`TruthCheck.summary` figures (of ``labels``) too.
    """
    frames = labels = ignored = elsewhere = 0
    truths: list[tuple[Any, np.ndarray, list[SelfLabel]]] = []
    done = False
    try:
        for i, shot in enumerate(shots):
            labs = labeller(shot)
            path = writer.add(shot.image, labs, shot.T_world_camera)
            writer.save(interrupted=True, elsewhere=labeller.elsewhere)
            if check is not None and shot.truth is not None:
                check.add(labs, shot.truth, (shot.image.shape[1], shot.image.shape[0]))
                truths.append((shot.truth, shot.T_world_camera, labs))
            frames, labels = frames + 1, labels + len(labs)
            ignored += sum(lab.ignore for lab in labs)
            if say is not None:
                say(f"frame {i + 1} ({shot.what}): {len(labs)} label(s) -> {path.name}")
        done = True
    finally:
        elsewhere = writer.save(interrupted=not done, elsewhere=labeller.elsewhere)
    out: dict[str, Any] = {
        "out": str(writer.out),
        "frames": frames,
        "labels": labels,
        "ignored": ignored,
        "unlabelled": labeller.unlabelled,
        "elsewhere": elsewhere,
    }
    if check is not None:
        for truth, T, labs in truths:  # the final known blocks, as saved
            check.add_elsewhere(labeller.elsewhere(T, labs), truth)
        out.update(check.summary())
    return out
