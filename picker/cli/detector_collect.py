"""``picker detector collect``: frames the arm labels itself. Thin: the options checked,
the rig opened, the arm moved through the task's survey poses and then approach views
above the blocks it saw (the task's own planners), each frame handed to
:func:`picker.detection.collect.collect`, which labels and writes it."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np

from picker.cli import group
from picker.cli._detector_args import SEED, int_in
from picker.cli._rig_args import add_backend_options, rig_spec


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """``picker detector collect``."""
    p = group(commands, "detector").add_parser(
        "collect",
        help="frames the arm takes and labels itself from each block's fiducial square",
        description=(
            "Move the camera through the survey poses and approach views above the blocks "
            "seen, save each frame (OUT/images/NNNNNN.png) and label every block whose "
            "fiducial square is found: IPPE pose through the calibrated camera, the cube's "
            "outline projected into the frame, its box (COCO OUT/annotations.json, iscrowd "
            "by the synthetic labels' rule). The class: --class (blocks of one class on the "
            "table) or --layout (a TOML of [[spot]] xy = [x, y] m, class = NAME: the nearest "
            "spot within a block side names a square's class; a square near none is left "
            "unlabelled and counted). On --sim/--hil the labels are scored against the "
            "renderer's truth. Prints one JSON summary; progress on stderr."
        ),
    )
    add_backend_options(p)
    p.add_argument("--intrinsics", help="camera calibration file (needed with --port)")
    p.add_argument("--mount", help="camera mount file from picker calibrate hand-eye")
    p.add_argument("--scene", help="scene file: block geometry, classes (sim/default.toml)")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--class", dest="label", metavar="NAME", help="every block's class")
    what.add_argument("--layout", metavar="FILE", help="TOML naming the class at each spot")
    p.add_argument("--n", type=int_in(1, 100_000, "count"), required=True, help="frames")
    p.add_argument("--out", required=True, help="data-set folder (new, or --append)")
    p.add_argument("--append", action="store_true", help="add to the set already in --out")
    p.add_argument("--seed", type=SEED, default=0, help="world and view seed (%(default)s)")
    p.add_argument(
        "--distractors",
        type=int_in(0, 50, "count"),
        default=None,
        help="--sim/--hil: props put on the table among the blocks (paper, tape, red "
        "look-alikes, blank cubes; default: drawn from the scene's [detector] distractors)",
    )
    p.set_defaults(func=cmd_collect)


def cmd_collect(args: argparse.Namespace) -> int:
    from picker.task.interrupts import sigterm_raises

    with sigterm_raises():  # SIGTERM stops the arm as Ctrl-C does; the set stays readable
        summary = _collect(args)
    print(json.dumps(summary))
    return 0


def _collect(args: argparse.Namespace) -> dict[str, Any]:

    from picker.detection.collect import Labeller, TruthCheck, Writer, collect, load_layout
    from picker.detection.config import load_randomisation
    from picker.detection.self_label import BlockShape
    from picker.errors import PickerError
    from picker.fiducials import load_config
    from picker.interfaces import WorldSource
    from picker.rigs.checks import check_rig
    from picker.rigs.open import open_rig

    # everything checked before the rig opens: the files, the class, the layout, --out
    checked = check_rig(rig_spec(args), args.seed)
    scene = checked.scene
    if args.label is not None and args.label not in scene.classes:
        raise PickerError(
            f"--class {args.label!r}: not a class of the scene {scene.path} "
            f"({', '.join(scene.classes)})"
        )
    if args.distractors is not None and checked.spec.backend == "real":
        raise PickerError("--distractors puts props on the simulated table: use --sim or --hil")
    spots = load_layout(args.layout, scene.classes) if args.layout else []
    rand, fiducials = load_randomisation(scene.path), load_config()
    info = {
        "collected": args.command_line,
        "scene": str(scene.path),
        "backend": checked.spec.backend,
        "seed": args.seed,
    }
    writer = Writer(args.out, scene.classes, args.append, info)
    with open_rig(checked) as rig:
        rig.arm.enable()  # safe start: holds where it is
        camera = rig.camera_model
        labeller = Labeller(
            camera, BlockShape.from_scene(scene), fiducials, rand, args.label, spots
        )
        simulated = isinstance(rig, WorldSource)
        if isinstance(rig, WorldSource):
            _put_down(rig.world, args.label, spots, scene.block_side)
            _clutter(rig.world, scene, rand, args.distractors, args.seed)
        check = TruthCheck() if simulated else None
        shots = _shots(rig, scene, rand, labeller, args.n, args.seed)
        return collect(shots, labeller, writer, check, say=lambda s: print(s, file=sys.stderr))


def _put_down(world: Any, label: str | None, spots: list, side: float) -> None:
    """The simulated person's part: the world's blocks made the class asked for (every
    block with ``--class``; with a layout, each block within a side of a spot its class)."""
    import math

    for b in world.blocks:
        xy = b.T_world_block[:2, 3]
        if label is not None:
            b.label = label
            continue
        near = [s for s in spots if math.dist(s.xy, xy) <= side]
        if near:
            b.label = min(near, key=lambda s: math.dist(s.xy, xy)).label


def _clutter(world: Any, scene: Any, rand: Any, count: int | None, seed: int) -> None:
    """Distractors on the simulated table, as the synthetic set's (none within reach of
    a block), so that the truth check sees whether one is ever labelled."""
    from picker.detection.synth import near_block
    from picker.sim.distractors import random_props

    rng = np.random.default_rng([seed, 18])
    if count is None:
        count = int(rng.integers(rand.distractors[0], rand.distractors[1] + 1))
    pad = 0.04
    (x0, x1), (y0, y1) = scene.region_x, scene.region_y
    props = random_props(
        rng, count, (x0 - pad, x1 + pad), (y0 - pad, y1 + pad), rand.red_distractor_p,
        scene.block_side,
    )  # fmt: skip
    world.props.extend(p for p in props if not near_block(p, world))


def _shots(rig: Any, scene: Any, rand: Any, labeller: Any, n: int, seed: int) -> Iterator[Any]:
    """``n`` frames: the survey poses first, then approach views above the blocks seen
    (heights and offsets drawn as the synthetic set's approach views are), again and again
    until ``n``; stops early when the survey saw no block or a whole round gives no frame."""
    from picker.errors import UnreachableError
    from picker.task.config import TaskConfig
    from picker.task.motion import Mover, UnsafeCommandError
    from picker.task.survey import cover_from_scene, survey_poses
    from picker.task.watchdog import FreshFrames

    cfg = TaskConfig()
    mover = Mover(rig, cfg)
    camera = FreshFrames(rig.camera, rig.clock, cfg.frame_timeout_s)  # a frozen camera stops it
    side = scene.block_side
    survey = survey_poses(
        rig.model, rig.camera_model, rig.q_home, cfg.survey_yaws, cover_from_scene(scene), side
    )
    rng = np.random.default_rng([seed, 17])
    taken = 0
    while taken < n:
        before = taken
        for q, what in _round(survey, labeller, rng, rand, mover, side, taken == 0):
            try:
                mover.move(q, what)
            except (UnreachableError, UnsafeCommandError):
                continue
            yield _shot(rig, camera, what)
            taken += 1
            if taken >= n:
                return
        if taken == before or not labeller.seen:  # no view left, or no block to approach
            why = "no block seen in the survey" if not labeller.seen else "no view reachable"
            print(f"{why}: stopped after {taken} of {n} frames", file=sys.stderr)
            return


def _round(
    survey: list, labeller: Any, rng: np.random.Generator, rand: Any, mover: Any, side: float,
    first: bool,
) -> Iterator[tuple[np.ndarray, str]]:  # fmt: skip
    """One round of views: the survey poses (the first round only), then one approach
    view above each block seen; joint angles solved from where the arm is at each."""
    from picker.errors import UnreachableError

    if first:
        for q in survey:
            yield q, "survey"
    for xy in list(labeller.seen):
        h = float(rng.uniform(*rand.approach_height))
        # half the synthetic set's offset: its block stays whole, so its square is found
        # (a block cut by the border, unlabelled, would train as background)
        off = rng.uniform(-rand.approach_offset, rand.approach_offset, 2) * h / 2
        try:
            q = mover.solve_camera_above(xy + off, side + h, mover.rig.arm.read_positions())
        except UnreachableError:
            continue
        yield q, "approach"


def _shot(rig: Any, camera: Any, what: str) -> Any:
    """The frame at the pose the arm has arrived at, and the camera's pose then."""
    from picker.detection.collect import Shot

    if camera.paced:  # a real camera's next frame may have been exposed during the move
        camera.read()
    frame = camera.read()
    T = rig.model.fk(rig.arm.read_positions(), "camera")
    return Shot(frame.image, T, what, getattr(rig.camera, "last_truth", None))
