"""``picker bench teach``: one ``detector teach`` end to end, timed and scored (JSON). Thin:
parse, call :func:`picker.bench.teach.bench_teach`, print JSON."""

from __future__ import annotations

import argparse
import json

from picker.cli.detector_teach import add_teach_options, add_teach_source, teach_options
from picker.task.interrupts import sigterm_raises


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    b = bench.add_parser(
        "teach",
        help="detector teach end to end on a scene (JSON: teach_s, map50, class_accuracy)",
        description=(
            "Run `picker detector teach` on SCENE from --from into a fresh folder under "
            "--root (renders included, nothing reused), then report teach_s (wall), map50 "
            "and class_accuracy on its held-out render, images, threads, each stage's "
            "seconds, and render_s with teach_s_over_render_s (the run's own rendering as "
            "the machine-speed baseline). Targets: map50 >= 0.95, class_accuracy >= 0.97, "
            "teach_s <= 1200 on 2 CPU cores. The folder is removed unless --keep."
        ),
    )
    add_teach_source(b)
    add_teach_options(b)
    b.set_defaults(threads=2)  # the bench's machine: 2 cores
    b.add_argument("--root", default="out/bench_teach", help="work folder (%(default)s)")
    b.add_argument("--keep", action="store_true", help="keep the taught model and renders")
    b.set_defaults(func=cmd_bench_teach)


def cmd_bench_teach(args: argparse.Namespace) -> int:
    from picker.bench.teach import bench_teach
    from picker.paths import resolve

    opts = teach_options(args)
    scene, source = resolve(args.scene, "sim"), resolve(args.source, "models")
    with sigterm_raises():
        r = bench_teach(scene, source, opts, args.root, args.keep, args.command_line)
    print(json.dumps(r))
    return 0
