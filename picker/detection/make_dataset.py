"""Write a synthetic dataset: ``DIR/images/NNNNNN.jpg`` and ``DIR/annotations.json`` (COCO).

The COCO ``info`` records how it was made (scene, seed, count, the randomisation ranges and
the command), which the model card copies. Images are rendered in worker processes; the
result is the same for any number of workers (image i depends on (seed, i) only).
"""

from __future__ import annotations

import multiprocessing as mp
import platform
import shlex
import sys
from dataclasses import replace
from pathlib import Path

from picker.detection.config import Randomisation, load_randomisation
from picker.detection.data import Annotation, ImageRecord, LabelledSet
from picker.detection.progress import Progress
from picker.detection.synth import SynthRenderer
from picker.fileio import atomic_write_bytes
from picker.sim.scene import load_scene

_WORKER: SynthRenderer | None = None
_OUT: Path | None = None


def _init(scene_path: str, rand: Randomisation, out: str) -> None:
    global _WORKER, _OUT
    import cv2

    cv2.setNumThreads(1)
    _WORKER = SynthRenderer(load_scene(scene_path), rand)
    _OUT = Path(out)


def _render_one(job: tuple[int, int]) -> tuple[int, list[tuple]]:
    seed, index = job
    assert _WORKER is not None and _OUT is not None
    s = _WORKER.sample(seed, index)
    name = f"images/{index:06d}.jpg"
    atomic_write_bytes(_OUT / name, s.jpeg)
    anns = [
        (tuple(float(v) for v in b), lab, bool(g))
        for b, lab, g in zip(s.boxes, s.labels, s.ignore, strict=True)
    ]
    return index, anns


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
    w, h = rand.image_size
    jobs = [(seed, i) for i in range(n)]
    results: dict[int, list[tuple]] = {}
    bar = Progress(n, "render", unit="img") if progress else None
    if workers <= 1:
        _init(str(scene_path), rand, str(out))
        it = map(_render_one, jobs)
        pool = None
    else:
        pool = mp.get_context("spawn").Pool(workers, _init, (str(scene_path), rand, str(out)))
        it = pool.imap(_render_one, jobs, chunksize=8)  # type: ignore[assignment]  # imap and map both iterate
    try:
        for index, anns in it:
            results[index] = anns
            if bar:
                bar.update(1)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    if bar:
        bar.close()
    images = [
        ImageRecord(
            out / f"images/{i:06d}.jpg", w, h, [Annotation(b, lab, g) for b, lab, g in results[i]]
        )
        for i in range(n)
    ]
    data = LabelledSet(sc.classes, images)
    info = {
        "description": "picker synthetic block images",
        "scene": str(scene_path),
        "seed": seed,
        "n": n,
        "image_size": [w, h],
        "randomisation": rand.as_dict(),
        "command": command or shlex.join(["picker", *sys.argv[1:]]),
        "python": platform.python_version(),
    }
    from picker.detection.coco import write_coco

    write_coco(out / "annotations.json", data, info)
    data.sources = [info]
    return data
