"""Write a synthetic dataset: ``DIR/images/NNNNNN.jpg`` and ``DIR/annotations.json`` (COCO).

The COCO ``info`` records how it was made (scene, seed, count, the randomisation ranges and
the command), which the model card copies. Images are rendered in worker processes; the
result is the same for any number of workers (image i depends on (seed, i) only).

Stopped early (Ctrl-C, SIGTERM, an error), the render ends at once: the workers, which
never see Ctrl-C themselves (it is blocked while they start), are killed, images
without a label are removed, and ``annotations.json`` lists the images done so far with
``info.interrupted`` set: a readable partial set.
"""

from __future__ import annotations

import platform
import re
import shlex
import shutil
import signal
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from picker.detection.config import Randomisation, load_randomisation
from picker.detection.data import Annotation, ImageRecord, LabelledSet
from picker.detection.progress import Progress
from picker.detection.synth import SynthRenderer
from picker.detection.workers import Workers
from picker.errors import OutputError
from picker.fileio import atomic_write_bytes, check_folder
from picker.sim.scene import load_scene

_WORKER: SynthRenderer | None = None
_OUT: Path | None = None


def _init(scene_path: str, rand: Randomisation, out: str, worker: bool = True) -> None:
    global _WORKER, _OUT
    import cv2

    if worker:
        # Ctrl-C is the parent's to handle: a worker that took it would print a traceback
        # and be replaced by the pool, rendering on.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    cv2.setNumThreads(1)
    _WORKER = SynthRenderer(load_scene(scene_path, warn=not worker), rand)  # parent warned
    _OUT = Path(out)


def _render_one(job: tuple[int, int]) -> tuple[int, list[tuple]]:
    seed, index = job
    assert _WORKER is not None and _OUT is not None
    s = _WORKER.sample(seed, index)
    atomic_write_bytes(_OUT / _image_name(index), s.jpeg)
    anns = [
        (tuple(float(v) for v in b), lab, bool(g))
        for b, lab, g in zip(s.boxes, s.labels, s.ignore, strict=True)
    ]
    return index, anns


def _image_name(index: int) -> str:
    return f"images/{index:06d}.jpg"


def _remove_unlabelled(out: Path, n: int, done: set[int]) -> None:
    """Delete this render's image files that have no labels (in flight when it stopped)
    and the temporary files of interrupted writes."""
    for i in range(n):
        if i not in done:
            (out / _image_name(i)).unlink(missing_ok=True)
    for tmp in (out / "images").glob(".*.tmp"):
        tmp.unlink(missing_ok=True)


def prepare_out(out: str | Path, overwrite: bool, keep_images: bool = False) -> Path | None:
    """Make ``out`` ready for a new set, before any work starts.

    A missing or empty folder is used as is. A non-empty one is refused unless
    ``overwrite``: then its ``annotations.json`` is kept as ``annotations.json.bak`` and
    the images an earlier render wrote (``images/NNNNNN.jpg``) are removed, so no stale
    image of the old set is left beside the new one (``keep_images`` for a merge, whose
    inputs may be those images). Other files are not touched.

    Returns:
        The backup of the old annotations.json, if one was made.

    Raises:
        OutputError: ``out`` is a file, not writable, or not empty without ``overwrite``.
    """
    out = check_folder(out, what="--out")
    old = sorted(out.iterdir()) if out.is_dir() else []
    if not old:
        return None
    if not overwrite:
        shown = ", ".join(p.name for p in old[:3]) + (", ..." if len(old) > 3 else "")
        raise OutputError(
            f"--out {out}: folder is not empty ({shown}); give --overwrite to replace the "
            "set in it (its annotations.json is kept as annotations.json.bak)"
        )
    bak = None
    if (out / "annotations.json").is_file():
        bak = out / "annotations.json.bak"
        shutil.copy2(out / "annotations.json", bak)
    if not keep_images:
        for f in (out / "images").glob("*.jpg"):
            if re.fullmatch(r"\d{6}\.jpg", f.name):
                f.unlink()
    return bak


def render_dataset(
    scene: str | Path,
    n: int,
    seed: int,
    out: str | Path,
    workers: int = 1,
    command: str | None = None,
    progress: bool = True,
    image_size: tuple[int, int] | None = None,
) -> LabelledSet:
    """Render ``n`` labelled images into ``out`` and write its COCO file.

    Args:
        scene: scene file whose ``[blocks]`` classes and ``[detector]`` ranges apply.
        n: number of images.
        seed: dataset seed (image i is drawn from (seed, i)).
        out: the dataset folder (created).
        workers: rendering processes.
        command: the command line to record (default: this process's argv).
        image_size: stored (w, h) px in place of the scene's ``detector.image_size``.

    Returns:
        The set written.
    """
    scene_path = Path(scene)
    sc = load_scene(scene_path)
    rand = load_randomisation(scene_path)
    if image_size is not None:
        rand = replace(rand, image_size=image_size)
    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    jobs = [(seed, i) for i in range(n)]
    results: dict[int, list[tuple]] = {}
    bar = Progress(n, "render", unit="img") if progress else None
    workers_ = None
    info = {
        "description": "picker synthetic block images",
        "scene": str(scene_path),
        "seed": seed,
        "n": n,
        "image_size": list(rand.image_size),
        "randomisation": rand.as_dict(),
        "command": command or shlex.join(["picker", *sys.argv[1:]]),
        "python": platform.python_version(),
    }
    if sc.faces:  # the photos the classes were painted from (a card shows what it learnt)
        info["faces"] = dict(sc.faces)
    try:
        if workers <= 1:
            _init(str(scene_path), rand, str(out), worker=False)
            it = map(_render_one, jobs)
        else:
            init_args = (str(scene_path), rand, str(out))
            workers_ = Workers(workers, _init, init_args, _render_one, jobs)
            it = workers_.results()  # each image as it finishes: a stop keeps all done
        for index, anns in it:
            results[index] = anns
            if bar:
                bar.update(1)
    except BaseException:
        if workers_ is not None:
            workers_.stop()  # killed at once: no traceback, no more writes
        _remove_unlabelled(out, n, set(results))
        partial = _labelled_set(sc.classes, out, rand.image_size, results)
        _write(out, partial, info | {"interrupted": True, "rendered": len(results)})
        where = out / "annotations.json"
        print(f"\nrender stopped: {len(results)} of {n} images kept in {where}", file=sys.stderr)
        raise
    if workers_ is not None:
        workers_.join()
    if bar:
        bar.close()
    data = _labelled_set(sc.classes, out, rand.image_size, results)
    _write(out, data, info)
    data.sources = [info]
    return data


def _labelled_set(
    classes: tuple[str, ...], out: Path, size: tuple[int, int], results: dict[int, list[tuple]]
) -> LabelledSet:
    w, h = size
    images = [
        ImageRecord(out / _image_name(i), w, h, [Annotation(b, lab, g) for b, lab, g in anns])
        for i, anns in sorted(results.items())
    ]
    return LabelledSet(classes, images)


def _write(out: Path, data: LabelledSet, info: dict[str, Any]) -> None:
    from picker.detection.coco import write_coco

    write_coco(out / "annotations.json", data, info)
