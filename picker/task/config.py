"""Parameters of the pick-and-place task (SI units) and the sorting map."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from picker.errors import ConfigError, PickerError

if TYPE_CHECKING:
    from picker.sim.table_motion import TableMotion
    from picker.task.survey import SurveyCover


@dataclass(frozen=True)
class TaskConfig:
    """How the task moves, checks and retries.

    Heights are of the tool frame (between the fingertips) above the table, except
    ``approach_height`` and ``look_height``, the camera's above the block's top face (the
    height of the alignment itself is s*'s, taught with the desired features).
    ``align_law`` is the alignment's servo-phase law, a name in
    :mod:`~picker.visual_servo.law_registry` (``picker run --law``); ``moving_law`` the one
    on a moving table (the scene's ``[motion]``), None: ``align_law`` there too.
    """

    survey_yaws: tuple[float, ...] = (0.0, 0.45, -0.45)  # waist turns of the survey pose [rad]
    detect_min_score: float = 0.6
    approach_height: float = 0.20  # camera above the block's top face before aligning [m]
    pregrasp_clearance: float = 0.05  # tool above the grasp pose before the descent [m]
    align_tol_px: float = 1.0  # RMS error that counts as aligned (0.35 mm at 0.24 m)
    align_law: str = "ibvs"
    moving_law: str | None = "kalman"  # a tracking law: the block moves while aligning
    look_height: float = 0.10  # camera above the block's top for the grasp's last look [m]
    lift_height: float = 0.09  # tool above the table while carrying [m]
    place_clearance: float = 0.008  # block bottom above the bin floor at release [m]
    descent_steps: int = 5  # Cartesian waypoints of a vertical descent or rise
    table_margin: float = 0.004  # no fingertip or camera below table + this [m]
    yaw_tolerance: float = math.radians(16.0)  # block yaw vs the jaws, modulo 90 deg
    grasp_opening_tol: float = 0.003  # |measured opening - block side| of a held block [m]
    grasp_min_load: float = 0.15  # gripper load that proves a squeeze
    squeeze: float = 0.012  # gripper goal this far inside the block's side [m]
    reacquire_s: float = 1.0  # ALIGN holds and looks again this long when fiducials vanish
    align_retries: int = 2  # re-surveys after lost fiducials, per block
    grasp_retries: int = 1  # re-align and grasp again after an unverified grasp
    frame_timeout_s: float = 0.2  # no fresh camera frame for this long: stop
    move_timeout_s: float = 8.0
    move_tol: float = 0.01  # rad

    def __post_init__(self) -> None:
        from picker.visual_servo.law_registry import check_law_name

        check_law_name(self.align_law, "TaskConfig.align_law")
        if self.moving_law is not None:
            check_law_name(self.moving_law, "TaskConfig.moving_law")


def parse_sort(text: str | None, classes: Sequence[str], bins: Mapping[str, str]) -> dict[str, str]:
    """``"cat=cat bin,fish=bird bin"`` -> {class: bin name}; default: each class to its bin.

    Args:
        text: the ``--sort`` option, or None.
        classes: the classes the scene (or detector) knows.
        bins: bin name -> the class it is labelled for.

    Raises:
        PickerError: an unknown class or bin, or a malformed pair (names both).

    Example:
        >>> parse_sort("cat=fish bin", ["cat", "fish"], {"cat bin": "cat", "fish bin": "fish"})
        {'cat': 'fish bin', 'fish': 'fish bin'}
    """
    out = {label: name for name, label in bins.items() if label in classes}
    if not text:
        return out
    for pair in text.split(","):
        cls, sep, bin_name = (s.strip() for s in pair.partition("="))
        if not sep or not cls or not bin_name:
            raise PickerError(f"--sort {text!r}: expected CLASS=BIN pairs, got {pair!r}")
        if cls not in classes:
            raise PickerError(f"--sort: unknown class {cls!r}; classes are {', '.join(classes)}")
        if bin_name not in bins:
            # accept the bin's label too: cat=fish means the fish bin
            by_label = [n for n, lab in bins.items() if lab == bin_name]
            if not by_label:
                raise PickerError(f"--sort: unknown bin {bin_name!r}; bins are {', '.join(bins)}")
            bin_name = by_label[0]
        out[cls] = bin_name
    return out


@dataclass
class Request:
    """What the user asked for: which classes, how many, and where each goes."""

    sort: dict[str, str]
    only: str | None = None
    count: int | None = None
    classes: tuple[str, ...] = field(default_factory=tuple)

    def wants(self, label: str) -> bool:
        return label in self.sort and (self.only is None or label == self.only)


@dataclass(frozen=True)
class BinPlace:
    name: str
    label: str
    center: tuple[float, float]  # base frame [m]
    size: tuple[float, float]  # [m]
    capacity: int | None = None  # blocks it holds (None: its slots, picker.task.bins)

    def contains(self, xy: Sequence[float], margin: float = 0.0) -> bool:
        return (
            abs(xy[0] - self.center[0]) <= self.size[0] / 2 + margin
            and abs(xy[1] - self.center[1]) <= self.size[1] / 2 + margin
        )


@dataclass(frozen=True)
class Table:
    """What the task knows of the table: block geometry, classes and bins (from the scene)."""

    block_side: float
    square_side: float
    classes: tuple[str, ...]
    bins: tuple[BinPlace, ...]
    survey_cover: SurveyCover | None = None  # views that cover the blocks (picker.task.survey)
    survey_again: int = 0  # surveys after the queue runs out (the scene's [survey] again)
    motion: TableMotion | None = None  # the scene's turntable or belt (picker.task.moving)

    @staticmethod
    def from_scene(scene: object) -> Table:
        """The task's view of a scene.

        Raises:
            ConfigError: two bins share a name, or a class has no bin (its blocks would be
                left out of the task), naming them and the scene file.
        """
        from picker.task.survey import cover_from_scene
        from picker.visual_servo.align_result import fiducial_square_side

        s = scene
        _check_bins(s)
        return Table(
            block_side=s.block_side,  # type: ignore[attr-defined]
            square_side=fiducial_square_side(
                s.block_side,  # type: ignore[attr-defined]
                s.fiducial_side,  # type: ignore[attr-defined]
                s.fiducial_inset,  # type: ignore[attr-defined]
            ),
            classes=tuple(s.classes),  # type: ignore[attr-defined]
            bins=tuple(
                BinPlace(b.name, b.label, tuple(b.center), tuple(b.size), b.capacity)
                for b in s.bins  # type: ignore[attr-defined]
            ),
            survey_cover=cover_from_scene(s),
            survey_again=int(s.survey.again),  # type: ignore[attr-defined]
            motion=getattr(s, "motion", None),
        )

    def bin(self, name: str) -> BinPlace:
        return next(b for b in self.bins if b.name == name)


def _check_bins(scene: object) -> None:
    path = getattr(scene, "path", "scene")
    names = [b.name for b in scene.bins]  # type: ignore[attr-defined]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigError(path, f"two bins are named {', '.join(map(repr, twice))}", key="bin")
    labels = {b.label for b in scene.bins}  # type: ignore[attr-defined]
    binless = [c for c in scene.classes if c not in labels]  # type: ignore[attr-defined]
    if binless:
        raise ConfigError(
            path,
            f"no bin for the class(es) {', '.join(binless)} (bins: "
            f"{', '.join(names) or 'none'}): the task would have nowhere to put their blocks",
            key="bin",
        )
