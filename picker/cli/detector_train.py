"""``picker detector train``: the whole recipe (backbone pre-training, detector, its
refinement, class stage) in one command. Thin: parse, call
:func:`picker.detection.recipe.run_recipe`, print JSON."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from picker.cli._detector_args import (
    BATCH,
    LR,
    SEED,
    THREADS,
    float_in,
    image_size,
    positive_int,
)
from picker.task.interrupts import sigterm_raises

_STAGES = ("pretrain", "detector", "refine", "classifier")


def _stages(s: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in s.split(",") if n.strip())
    bad = [n for n in names if n not in _STAGES]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"expected a comma list of {', '.join(_STAGES)}, got {s!r}"
        )
    return tuple(n for n in _STAGES if n in names)  # always in the recipe's order


def add_train(g: argparse._SubParsersAction) -> None:
    """``picker detector train`` (added by :mod:`picker.cli.detector`, in its place in the
    group's --help: this module has no ``register`` of its own)."""
    t = g.add_parser(
        "train",
        help="train a detector from random init: the whole recipe in one command",
        description=(
            "Train on one or more datasets (COCO JSON or Pascal VOC folders, merged) from "
            "random initialisation, every stage of the model card in order: 'pretrain' (the "
            "backbone as a crop classifier), 'detector' (the Faster R-CNN from it, one pass "
            "over the data), 'refine' (the detector again at a lower rate, its box head at "
            "the full rate: tighter boxes) and 'classifier' (the class stage, "
            "MODEL/classifier.pt). Progress on stderr; "
            "checkpoints in OUT; --resume continues the recipe where it stopped, across "
            "stages; one seed gives the same weights on the CPU. The defaults are the "
            "recipe. Before the recipe, this command trained the detector only: "
            "--stages detector does that (with --init, --reset-head, --epochs, ... as "
            "before); picker detector pretrain / train-classifier still run one stage. "
            "The detector flags' defaults are now the recipe's: --epochs 1 (was 10), --lr "
            "1e-3 (2e-3), --cls-weight 2 (1), --box-positive-fraction 0.5 (0.25), "
            "--input-size 320x240 (was the data's image size). Under torchrun each process "
            "trains its share (see the README, 'Train on a GPU box')."
        ),
    )
    t.add_argument("--data", nargs="+", required=True, help="dataset folders or COCO files")
    t.add_argument("--out", required=True, help="model folder, e.g. models/NAME")
    t.add_argument(
        "--stages", type=_stages, default=_STAGES, help="(pretrain,detector,refine,classifier)"
    )
    t.add_argument("--seed", type=SEED, default=0, help="every stage's seed (%(default)s)")
    t.add_argument("--threads", type=THREADS, default=1, help="CPU threads (%(default)s)")
    t.add_argument("--device", default=None, help="cpu or cuda (default: cuda when present)")
    t.add_argument("--max-steps", type=positive_int, default=None, help="stop each stage early")
    t.add_argument("--resume", action="store_true", help="continue the recipe in OUT")
    t.add_argument("--overwrite", action="store_true", help="replace the model in OUT")
    p = t.add_argument_group("pretrain stage")
    p.add_argument("--pretrain-steps", type=positive_int, default=2000)
    p.add_argument("--pretrain-batch", type=BATCH, default=64, help="crops per step")
    p.add_argument("--pretrain-lr", type=LR, default=2e-3)
    d = t.add_argument_group("detector stage (the flags of the detector-only train)")
    d.add_argument("--epochs", type=positive_int, default=1)
    d.add_argument("--batch-size", type=BATCH, default=4)
    d.add_argument("--lr", type=LR, default=1e-3)
    d.add_argument("--input-size", type=image_size, default=(320, 240), metavar="WxH")
    d.add_argument("--val-fraction", type=float_in(0.0, 0.5, "fraction"), default=0.05)
    d.add_argument("--eval-every", type=positive_int, default=1000, help="steps")
    d.add_argument("--head-lr-scale", type=float_in(0.0, 10.0, "scale", True), default=0.1)
    d.add_argument("--init", nargs="+", default=None, help="weights loaded after pretrain's")
    d.add_argument("--reset-head", action="store_true", help="with --init: a new box head")
    d.add_argument("--cls-weight", type=float_in(0.0, 100.0, "weight"), default=2.0)
    d.add_argument(
        "--box-positive-fraction", type=float_in(0.0, 1.0, "fraction", True), default=0.5
    )
    r = t.add_argument_group("refine stage (the detector again, from its last checkpoint)")
    r.add_argument("--refine-steps", type=positive_int, default=712)
    r.add_argument("--refine-lr", type=LR, default=3e-4)
    r.add_argument("--refine-head-lr-scale", type=float_in(0.0, 10.0, "scale", True), default=1.0)
    c = t.add_argument_group("classifier stage")
    c.add_argument("--classifier-steps", type=positive_int, default=1600)
    c.add_argument("--classifier-batch", type=BATCH, default=128, help="crops per step")
    c.add_argument("--classifier-lr", type=LR, default=2e-3)
    t.set_defaults(func=cmd_train)


def recipe_options(args: argparse.Namespace):  # -> RecipeOptions (imported late)
    """The recipe's options from the command line."""
    from picker.detection.pretrain import PretrainOptions
    from picker.detection.recipe import RecipeOptions
    from picker.detection.train import TrainOptions
    from picker.detection.train_classifier import ClassifierOptions

    common = dict(seed=args.seed, threads=args.threads, max_steps=args.max_steps)
    box = dict(  # the detector's and the refine stage's
        batch_size=args.batch_size,
        val_fraction=args.val_fraction,
        eval_every=args.eval_every,
        device=args.device,
        head_lr_scale=args.head_lr_scale,
        cls_weight=args.cls_weight,
        box_positive_fraction=args.box_positive_fraction,
        input_size=args.input_size,
    )
    return RecipeOptions(
        stages=args.stages,
        pretrain=PretrainOptions(
            steps=args.pretrain_steps, batch_size=args.pretrain_batch, lr=args.pretrain_lr, **common
        ),
        detector=TrainOptions(
            epochs=args.epochs,
            lr=args.lr,
            init=args.init,
            reset_head=args.reset_head,
            **box,
            **common,
        ),
        refine=TrainOptions(
            steps=args.refine_steps,
            lr=args.refine_lr,
            **(box | {"head_lr_scale": args.refine_head_lr_scale}),
            **(common | {"seed": args.seed + 1}),  # a new epoch order
        ),
        classifier=ClassifierOptions(
            steps=args.classifier_steps,
            batch_size=args.classifier_batch,
            lr=args.classifier_lr,
            eval_every=max(args.classifier_steps // 4, 1),
            **common,
        ),
    )


def cmd_train(args: argparse.Namespace) -> int:
    from picker.detection.recipe import run_recipe
    from picker.errors import OutputError

    if (Path(args.out) / "model.pt").exists() and not (args.resume or args.overwrite):
        raise OutputError(
            f"--out {args.out}: holds a trained model (model.pt); give --resume to continue "
            "its run or --overwrite to replace it"
        )
    opts = recipe_options(args)
    with sigterm_raises():  # checkpoints are atomic: exit 143, --resume continues
        card = run_recipe(args.data, args.out, opts, args.resume, args.command_line)
    if os.environ.get("RANK", "0") == "0":  # under torchrun, one summary
        print(json.dumps({"out": args.out, **_figures(card)}))
    return 0


def _figures(card: dict) -> dict:
    if "stopped" in card:
        return {"stopped": card["stopped"]}
    return {
        "stages": list(card["recipe"]["stages"]),
        "validation": card.get("validation"),
        "classifier_val_accuracy": (card.get("classifier") or {}).get("val_accuracy"),
    }
