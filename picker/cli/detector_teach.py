"""``picker detector teach``: fine-tune a detector for a scene's own blocks. Thin: parse,
call :func:`picker.detection.teach.teach`, print JSON."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from picker.cli import group
from picker.cli._detector_args import BATCH, LR, SEED, THREADS, image_size, int_in, positive_int
from picker.task.interrupts import sigterm_raises


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """``picker detector teach``."""
    p = group(commands, "detector").add_parser(
        "teach",
        help="fine-tune a detector for the scene's blocks (renders, collected frames)",
        description=(
            "Teach a detector the classes of SCENE (its [blocks.faces] photos or glyphs): "
            "render a training and a held-out set of the scene into --work, fine-tune "
            "--from's box finder (its box predictor resized to the scene's classes) and its "
            "class stage (last layer resized) on the renders and on the frames of --collected "
            "(picker detector collect; every 5th held out), evaluate on the held-out render "
            "(and held-out frames) and write the model and its card to --out. Progress on "
            "stderr; checkpoints in --out; --resume continues an interrupted teach where it "
            "stopped. Then: picker run --scene SCENE --detector OUT."
        ),
    )
    add_teach_source(p)
    p.add_argument("--out", required=True, help="model folder to write, e.g. models/NAME")
    p.add_argument("--collected", nargs="+", default=[], metavar="DIR", help="collected sets")
    p.add_argument("--work", default=None, help="renders go here (default: out/teach/NAME)")
    add_teach_options(p)
    p.add_argument("--max-steps", type=positive_int, default=None, help="stop a stage early")
    p.add_argument("--resume", action="store_true", help="continue the teach in --out")
    p.add_argument("--overwrite", action="store_true", help="replace the model in --out")
    p.set_defaults(func=cmd_teach)


def add_teach_source(p: argparse.ArgumentParser) -> None:
    """What the teach learns and starts from: ``--scene`` and ``--from``."""
    p.add_argument("--scene", required=True, help="scene file whose blocks to learn")
    p.add_argument("--from", dest="source", default="models/blocks", help="(%(default)s)")


def add_teach_options(p: argparse.ArgumentParser) -> None:
    """The teach's data and training options (``detector teach`` and ``bench teach``)."""
    p.add_argument("--images", type=int_in(1, 1_000_000, "images"), default=300)
    p.add_argument("--heldout", type=int_in(1, 1_000_000, "images"), default=60)
    p.add_argument("--image-size", type=image_size, default=(640, 480), metavar="WxH")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--workers", type=int_in(1, 64, "workers"), default=1, help="renderers")
    p.add_argument("--detector-steps", type=positive_int, default=150)
    p.add_argument("--detector-lr", type=LR, default=3e-4)
    p.add_argument("--batch-size", type=BATCH, default=4, help="detector images per step")
    p.add_argument("--classifier-steps", type=positive_int, default=600)
    p.add_argument("--classifier-lr", type=LR, default=1e-3)
    p.add_argument("--classifier-batch", type=BATCH, default=128, help="crops per step")
    p.add_argument(
        "--class-views",
        type=int,
        choices=range(1, 9),
        default=8,
        metavar="1-8",
        help="crop symmetries the class stage averages over in evaluation (%(default)s)",
    )
    p.add_argument("--threads", type=THREADS, default=1, help="CPU threads (%(default)s)")
    p.add_argument("--device", default=None, help="cpu or cuda (default: cuda when present)")


def teach_options(args: argparse.Namespace):
    """:class:`TeachOptions` from the options of :func:`add_teach_options`."""
    from picker.detection.teach import TeachOptions

    return TeachOptions(
        images=args.images,
        heldout=args.heldout,
        image_size=args.image_size,
        seed=args.seed,
        workers=args.workers,
        detector_steps=args.detector_steps,
        detector_lr=args.detector_lr,
        batch_size=args.batch_size,
        classifier_steps=args.classifier_steps,
        classifier_lr=args.classifier_lr,
        classifier_batch=args.classifier_batch,
        class_views=args.class_views,
        threads=args.threads,
        device=args.device,
        max_steps=getattr(args, "max_steps", None),
    )


def cmd_teach(args: argparse.Namespace) -> int:
    from picker.detection.teach import describe, teach
    from picker.errors import OutputError
    from picker.paths import resolve

    out = Path(args.out)
    if (out / "model.pt").exists() and not (args.resume or args.overwrite):
        raise OutputError(
            f"--out {out}: holds a trained model (model.pt); give --resume to continue "
            "its teach or --overwrite to replace it"
        )
    source = resolve(args.source, "models")
    if out.resolve() == Path(source).resolve():
        raise OutputError(f"--out {out}: is --from; teach writes a new model folder")
    opts = teach_options(args)
    work = args.work or Path("out") / "teach" / out.name
    scene = resolve(args.scene, "sim")
    with sigterm_raises():  # checkpoints are atomic: exit 143, --resume continues
        card = teach(scene, source, out, work, args.collected, opts, args.resume, args.command_line)
    print(json.dumps(describe(card)))
    return 0
