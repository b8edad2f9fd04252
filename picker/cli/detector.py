"""``picker detector ...``: synthetic data, training, evaluation, prediction; and
``picker bench detector``. Thin: parse, call :mod:`picker.detection`, print."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from picker.cli import group
from picker.cli._detector_args import (
    BATCH,
    LR,
    SEED,
    THREADS,
    float_in,
    image_size,
    int_in,
    positive_int,
)
from picker.cli.detector_train import add_train
from picker.task.interrupts import sigterm_raises


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """The ``picker detector ...`` commands and ``picker bench detector``."""
    g = group(commands, "detector")
    _add_dataset(g)
    add_train(g)
    _add_pretrain(g)
    _add_train_classifier(g)
    _add_eval(g)
    _add_predict(g)
    _add_bench_detector(bench)


def _add_dataset(g: argparse._SubParsersAction) -> None:
    p = g.add_parser(
        "dataset",
        help="render labelled synthetic images (COCO JSON) with domain randomisation",
        description=(
            "Render N labelled images of the simulated table into OUT/images/ with "
            "OUT/annotations.json (COCO). The randomisation ranges are the scene's [detector] "
            "table. With --merge, instead merge existing COCO / Pascal VOC datasets into OUT."
        ),
    )
    p.add_argument("--scene", default=None, help="scene file (default: sim/default.toml)")
    p.add_argument(
        "--n", type=int_in(1, 10_000_000, "count"), default=3000, help="images (%(default)s)"
    )
    p.add_argument("--seed", type=SEED, default=0, help="dataset seed (%(default)s)")
    p.add_argument("--out", required=True, help="dataset folder (missing or empty)")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the set in a non-empty --out (annotations.json kept as .bak)",
    )
    p.add_argument(
        "--workers", type=int_in(1, 64, "workers"), default=1, help="processes (%(default)s)"
    )
    p.add_argument(
        "--image-size",
        type=image_size,
        default=None,
        metavar="WxH",
        help="stored image size, px (default: the scene's detector.image_size)",
    )
    p.add_argument(
        "--merge",
        nargs="+",
        metavar="DATA",
        help="merge these COCO/VOC datasets into OUT/annotations.json instead of rendering",
    )
    p.set_defaults(func=cmd_dataset)


def _add_pretrain(g: argparse._SubParsersAction) -> None:
    q = g.add_parser(
        "pretrain",
        help="pre-train the backbone as a classifier on block crops (an --init for train)",
    )
    q.add_argument("--data", nargs="+", required=True, help="dataset folders or COCO files")
    q.add_argument("--out", required=True, help="weights file to write")
    q.add_argument("--steps", type=positive_int, default=600)
    q.add_argument("--batch-size", type=BATCH, default=64)
    q.add_argument("--lr", type=LR, default=2e-3)
    q.add_argument("--seed", type=SEED, default=0)
    q.add_argument("--threads", type=THREADS, default=1)
    q.add_argument("--init", default=None, help="start from a detector's backbone")
    q.set_defaults(func=cmd_pretrain)


def _add_train_classifier(g: argparse._SubParsersAction) -> None:
    c = g.add_parser(
        "train-classifier",
        help="train the class stage: a crop classifier that names each detected block",
        description=(
            "Train the detector's class stage on the labelled boxes of the datasets and "
            "write MODEL/classifier.pt beside the detector's weights (classes from MODEL's "
            "card). The detector then names each box from this network's view of its "
            "pixels. Checkpoints to MODEL/checkpoint_classifier.pt; --resume continues."
        ),
    )
    c.add_argument("--data", nargs="+", required=True, help="dataset folders or COCO files")
    c.add_argument("--model", required=True, help="detector folder (models/NAME)")
    c.add_argument("--steps", type=positive_int, default=4000, help="(%(default)s)")
    c.add_argument("--batch-size", type=BATCH, default=128, help="(%(default)s)")
    c.add_argument("--lr", type=LR, default=2e-3, help="peak learning rate (%(default)s)")
    c.add_argument("--seed", type=SEED, default=0)
    c.add_argument("--eval-every", type=positive_int, default=500, help="steps")
    c.add_argument("--threads", type=THREADS, default=1, help="CPU threads (%(default)s)")
    c.add_argument("--max-steps", type=positive_int, default=None, help="stop early")
    c.add_argument("--resume", action="store_true", help="continue from the checkpoint")
    c.set_defaults(func=cmd_train_classifier)


def _add_eval(g: argparse._SubParsersAction) -> None:
    e = g.add_parser(
        "eval",
        help="COCO mAP, per-class AP and class confusion of weights on a dataset",
    )
    e.add_argument("--weights", required=True, help="model folder (models/NAME)")
    e.add_argument("--data", nargs="+", required=True, help="dataset folders or COCO files")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.add_argument("--out", default=None, help="write the worst images here")
    e.add_argument("--threads", type=THREADS, default=1)
    e.add_argument(
        "--class-views",
        type=int,
        choices=range(1, 9),
        default=8,
        metavar="1-8",
        help="crop symmetries the class stage averages over (%(default)s)",
    )
    e.add_argument(
        "--record",
        action="store_true",
        help="add the figures to the model card (models/NAME/model.json, README.md)",
    )
    e.set_defaults(func=cmd_eval)


def _add_predict(g: argparse._SubParsersAction) -> None:
    r = g.add_parser("predict", help="detect blocks in images and draw the boxes")
    r.add_argument("images", nargs="+", help="image files")
    r.add_argument("--weights", default="models/blocks", help="model folder (%(default)s)")
    r.add_argument("--out", required=True, help="folder for the drawn images")
    r.add_argument(
        "--score",
        type=float_in(0.0, 1.0, "score"),
        default=0.5,
        help="score threshold (%(default)s)",
    )
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=cmd_predict)


def _add_bench_detector(bench: argparse._SubParsersAction) -> None:
    b = bench.add_parser(
        "detector",
        help="detector CPU latency per 640x480 frame vs torchvision's stock model",
        description=(
            "Time our detector and, on the same frames in the same run, torchvision's stock "
            "fasterrcnn_mobilenet_v3_large_320_fpn (random weights) on the CPU. JSON: "
            "latency_ms_median, latency_ms_p95, baseline_ms_median, baseline_ms_p95, "
            "latency_ratio (ours / baseline)."
        ),
    )
    b.add_argument("--weights", default="models/blocks")
    b.add_argument("--frames", type=int_in(1, 100_000, "frames"), default=40)
    b.add_argument("--threads", type=THREADS, default=1)
    b.add_argument("--seed", type=SEED, default=0)
    b.set_defaults(func=cmd_bench_detector)


def cmd_dataset(args: argparse.Namespace) -> int:
    from picker.detection.make_dataset import prepare_out, render_dataset

    if args.merge:
        from picker.detection.coco import write_coco
        from picker.detection.data import load_datasets

        data = load_datasets(args.merge)  # every input read and checked before --out changes
        bak = prepare_out(args.out, args.overwrite, keep_images=True)
        write_coco(Path(args.out) / "annotations.json", data, {"merged": args.merge})
        print(f"merged {len(data)} images, classes {list(data.classes)} -> {args.out}")
        if bak:
            print(f"previous annotations kept as {bak}")
        return 0
    scene = _scene_path(args.scene)
    bak = prepare_out(args.out, args.overwrite)
    if bak:
        print(f"previous annotations kept as {bak}", file=sys.stderr)

    # SIGTERM (``timeout``, ``systemctl stop``) stops the render as Ctrl-C does: workers
    # terminated, a readable partial set; main exits 143 (Ctrl-C: 130).
    with sigterm_raises():
        data = render_dataset(
            scene, args.n, args.seed, args.out, args.workers, image_size=args.image_size
        )
    boxes = sum(len(im.annotations) for im in data.images)
    print(f"wrote {len(data)} images, {boxes} boxes, classes {list(data.classes)} -> {args.out}")
    return 0


def _scene_path(scene: str | None) -> Path:
    """The scene as ``run`` finds it: the shipped default, or a path given (tried as is,
    then in the shipped ``sim/``), so the command works outside the checkout's root."""
    from picker.paths import default_scene_path, resolve

    return default_scene_path() if scene is None else resolve(scene, "sim")


def cmd_train_classifier(args: argparse.Namespace) -> int:
    import shlex

    from picker.detection.train_classifier import ClassifierOptions, train_classifier

    opts = ClassifierOptions(
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        eval_every=args.eval_every,
        threads=args.threads,
        max_steps=args.max_steps,
    )
    command = shlex.join(["picker", *sys.argv[1:]])
    with sigterm_raises():
        report = train_classifier(args.data, args.model, opts, resume=args.resume, command=command)
    print(json.dumps({k: v for k, v in report.items() if k != "history"}))
    return 0


def cmd_pretrain(args: argparse.Namespace) -> int:
    import shlex

    from picker.detection.pretrain import PretrainOptions, pretrain

    opts = PretrainOptions(
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        threads=args.threads,
        init=args.init,
    )
    command = shlex.join(["picker", *sys.argv[1:]])
    with sigterm_raises():
        report = pretrain(args.data, args.out, opts, command)
    print(json.dumps(report))
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    import torch

    from picker.detection.detector import evaluate_weights

    torch.set_num_threads(args.threads)
    with sigterm_raises():
        res = evaluate_weights(
            args.weights, args.data, out=args.out, record=args.record, class_views=args.class_views
        )
    if args.json:
        print(json.dumps(res))
        return 0
    if res.get("card_backup"):
        print(f"recorded in the card; the previous one kept as {res['card_backup']}")
    print(f"images {res['images']}, boxes {res['boxes']}")
    print(
        f"ignored boxes {res['ignored_boxes']} (COCO iscrowd / VOC difficult: too hidden or "
        "cut to name); they count neither as misses nor, with "
        f"{res['ignored_detections']} detections on them, as false positives"
    )
    print(
        f"at score >= {res['score_threshold']}: misses {res['misses']}, "
        f"false positives {res['false_positives']}"
    )
    print(f"mAP@0.5       {res['map50']}")
    print(f"mAP@[.5:.95]  {res['map50_95']}")
    for c, ap in res["per_class_ap"].items():
        print(f"AP@0.5 {c:<10} {ap}")
    print(f"class accuracy of matched boxes {res['class_accuracy']}")
    classes = list(res["confusion"])
    print("confusion (rows true, columns predicted): " + " ".join(classes))
    for c in classes:
        print(f"  {c:<10} " + " ".join(f"{res['confusion'][c][q]:>5}" for q in classes))
    return 0


def cmd_predict(args: argparse.Namespace) -> int:
    from picker.detection.detector import predict_files

    results = predict_files(args.weights, args.images, args.out, args.score)
    if args.json:
        images = [
            {
                "image": str(path),
                "drawn": str(drawn),
                "detections": [
                    {"label": d.label, "score": round(d.score, 4), "box_px": list(d.box_px)}
                    for d in dets
                ],
            }
            for path, drawn, dets in results
        ]
        print(json.dumps({"weights": str(args.weights), "score": args.score, "images": images}))
        return 0
    for path, _, dets in results:
        print(f"{path}: " + ", ".join(f"{d.label} {d.score:.2f}" for d in dets), file=sys.stdout)
    return 0


def cmd_bench_detector(args: argparse.Namespace) -> int:
    from picker.bench.detector import bench_detector

    print(json.dumps(bench_detector(args.weights, args.frames, args.threads, args.seed)))
    return 0
