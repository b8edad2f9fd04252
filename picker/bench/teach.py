"""``picker bench teach``: ``picker detector teach`` end to end on a scene, timed and scored.

One teach from ``source`` (default the shipped ``models/blocks``) into a fresh folder: the
scene's training and held-out renders, the box finder and class stage fine-tuned, the
held-out render evaluated (:func:`picker.detection.teach.teach`). Reported: ``teach_s``
(wall, everything), ``map50`` and ``class_accuracy`` on the held-out render, ``images``
(held-out images), ``threads``. Wall time means little alone on a shared machine, so the
run's own rendering of the training set is the baseline: ``render_s`` and
``teach_s_over_render_s`` (a slower machine slows both). Targets (issue 17, a scene of four
classes given only as photos): ``map50 >= 0.95``, ``class_accuracy >= 0.97``, ``teach_s <=
1200`` on 2 CPU cores.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from picker.detection.teach import TeachOptions, describe, teach

TARGETS = {"map50": 0.95, "class_accuracy": 0.97, "teach_s": 1200.0}


def bench_teach(
    scene: str | Path,
    source: str | Path,
    opts: TeachOptions,
    root: str | Path = "out/bench_teach",
    keep: bool = False,
    command: str = "",
) -> dict[str, Any]:
    """Teach ``scene``'s classes from ``source`` in a new folder under ``root``; the figures.

    The renders and the model go to a fresh folder (no render reused from an earlier run,
    so ``teach_s`` counts all of it), removed afterwards unless ``keep``.
    """
    Path(root).mkdir(parents=True, exist_ok=True)
    run_dir = Path(tempfile.mkdtemp(prefix=f"{Path(scene).stem}_s{opts.seed}_", dir=root))
    try:
        t0 = time.perf_counter()
        card = teach(scene, source, run_dir / "model", run_dir / "work", opts=opts,
                     command=command)  # fmt: skip
        teach_s = time.perf_counter() - t0
        fig = describe(card)
        stages = card["teach"]["stages"]
    finally:
        if not keep:
            shutil.rmtree(run_dir, ignore_errors=True)
    render_s = float(stages["render"]["seconds"])
    out = {
        "scene": str(scene),
        "from": str(source),
        "seed": opts.seed,
        "teach_s": round(teach_s, 1),
        "map50": fig["map50"],
        "class_accuracy": fig["class_accuracy"],
        "images": fig["images"],
        "threads": opts.threads,
        "classes": fig["classes"],
        "stage_s": {k: v.get("seconds") for k, v in stages.items()},
        "render_s": round(render_s, 1),
        "teach_s_over_render_s": round(teach_s / render_s, 2) if render_s > 0 else None,
        "options": {
            k: getattr(opts, k)
            for k in ("images", "heldout", "detector_steps", "classifier_steps", "image_size")
        },
        "targets": TARGETS,
        "targets_met": bool(
            fig["map50"] >= TARGETS["map50"]
            and (fig["class_accuracy"] or 0.0) >= TARGETS["class_accuracy"]  # None: no match
            and teach_s <= TARGETS["teach_s"]
        ),
        "hardware": card["teach"]["hardware"],
    }
    if keep:
        out["kept"] = str(run_dir)
    return out
