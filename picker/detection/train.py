"""Training the block detector: AdamW with warm-up and cosine decay, periodic validation,
checkpoints for ``--resume``, and the weights with their model card.

Deterministic on the CPU for a given seed, thread count and data: the model's init comes
from ``torch.manual_seed(seed)``, the image order and flips of epoch e from (seed, e), and a
resumed run continues the same sequence (optimizer, schedule and RNG state are in the
checkpoint). Files in the output folder: ``checkpoint.pt`` (everything, for resuming; not
for shipping), ``model.pt`` + ``model.json`` + ``README.md`` (the latest validated weights).
"""

from __future__ import annotations

import copy
import io
import math
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from picker.detection.card import (
    WEIGHTS,
    check_state,
    read_card,
    read_torch_file,
    save_weights,
    write_card,
)
from picker.detection.data import LabelledSet, check_classes, load_datasets
from picker.detection.distributed import (
    Dist,
    barrier,
    device_for,
    digests,
    from_env,
    rank_slice,
    record_ranks,
    sync_buffers,
    wrap,
)
from picker.detection.errors import DatasetError, ModelCardError
from picker.detection.evaluate import evaluate, predict_records
from picker.detection.model import (
    ModelConfig,
    build_model,
    recalibrate_batchnorm,
)
from picker.detection.progress import Progress
from picker.detection.tensors import record_tensors
from picker.detection.train_card import card_history, finish_card, new_card
from picker.fileio import atomic_write_bytes

CHECKPOINT = "checkpoint.pt"


@dataclass
class TrainOptions:
    """Hyper-parameters and bookkeeping of one training run."""

    epochs: int = 10
    batch_size: int = 4
    lr: float = 2e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 100
    seed: int = 0
    val_fraction: float = 0.05
    val_max: int = 100  # at most this many validation images per evaluation
    eval_every: int = 250  # steps
    checkpoint_minutes: float = 3.0
    bn_images: int = 64  # training images that re-estimate BatchNorm statistics
    head_lr_scale: float = 0.1  # the box head's learning rate, relative to ``lr``
    init: str | list[str] | None = None  # start from these weights (model folder,
    # model.pt, checkpoint.pt or a pre-trained backbone); several are loaded in order
    reset_head: bool = False  # with ``init``: keep the backbone and RPN, a new box head
    cls_weight: float = 1.0  # weight of the box classifier's loss
    box_positive_fraction: float = 0.25  # share of block RoIs in the box head's sample
    threads: int = 1  # on a loaded, shared 2-core machine 2 threads ran 0.3 steps/s, 1 ran 5.8
    device: str | None = None  # None: CUDA when present, else CPU
    max_steps: int | None = None  # stop early (smoke tests, time boxes)
    steps: int | None = None  # the schedule's length in steps, in place of ``epochs``
    model_config: ModelConfig | None = None  # the network's shape (default: from the data)
    input_size: tuple[int, int] | None = None  # default: the dataset's image size
    progress: bool = True


def lr_factor(step: int, total: int, warmup: int, floor: float = 0.05) -> float:
    """Learning-rate multiplier: linear warm-up from 0.1 over ``warmup`` steps, then a
    cosine from 1 down to ``floor`` at step ``total``."""
    if step < warmup:
        return 0.1 + 0.9 * step / warmup
    t = (step - warmup) / max(total - warmup, 1)
    return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * min(t, 1.0)))


def _order(n: int, seed: int, epoch: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng([seed, epoch])
    return rng.permutation(n), rng.random(n) < 0.5


def _classes_and_size(data: LabelledSet, opts: TrainOptions) -> tuple[tuple[str, ...], tuple]:
    size = opts.input_size
    if size is None:
        sizes = {(im.width, im.height) for im in data.images}
        size = max(sizes) if len(sizes) == 1 else (320, 240)
        info = [s.get("image_size") for s in data.sources if s.get("image_size")]
        if info:
            size = tuple(info[0])  # type: ignore[arg-type]  # set when the model was built
    return data.classes, (int(size[0]), int(size[1]))


def _config(data: LabelledSet, opts: TrainOptions, ckpt: dict | None) -> ModelConfig:
    """The network's shape: the checkpoint's, ``opts.model_config``, or from the data."""
    if ckpt is not None:
        return ModelConfig.from_dict(ckpt["config"])
    classes, size = _classes_and_size(data, opts)
    return opts.model_config or ModelConfig(classes=classes, input_size=size)


def train(
    data_paths: list[str | Path],
    out: str | Path,
    opts: TrainOptions,
    resume: bool = False,
    command: str | None = None,
) -> dict[str, Any]:
    """Train on the merged datasets, write the weights, the card and checkpoints to ``out``.

    Returns:
        The model card (dict), with the last validation figures.

    Raises:
        DatasetError: unreadable data, no labelled box in it, or (resuming) data with
            classes the model lacks.
        ModelCardError: ``resume`` without a checkpoint in ``out``.
    """
    out = Path(out)
    ckpt_path = out / CHECKPOINT
    if resume and not ckpt_path.is_file():  # else it would start afresh over the weights there
        raise ModelCardError(ckpt_path, "no checkpoint to resume from")
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(opts.threads)
    d = from_env(want_cuda=device_for(Dist(), opts.device).type == "cuda")
    device = device_for(d, opts.device)
    data = _training_data(data_paths)
    ckpt = read_torch_file(ckpt_path, "picker detector checkpoint") if resume else None
    cfg = _config(data, opts, ckpt)
    check_classes(data, cfg.classes, data_paths[0])
    train_set, val_set = data.split(opts.val_fraction)
    if opts.val_max and len(val_set) > opts.val_max:
        val_set.images = val_set.images[: opts.val_max]
    model, optim, init_report = _start(cfg, opts, device, ckpt)
    per_epoch = max(len(train_set) // (opts.batch_size * d.world), 1)
    total = opts.steps or opts.epochs * per_epoch
    run = _Run(model, wrap(model, d, device), optim, cfg, opts, device, d, out, per_epoch, total)
    if ckpt is not None:
        run.step, run.seconds, run.last_eval = ckpt["step"], ckpt["seconds"], ckpt.get("last_eval")
    command = command or shlex.join(["picker", *sys.argv[1:]])
    card = new_card(cfg, data, opts, command, model, out)
    card["training"]["total_steps"] = total
    card_history(card, opts, out, command, resumed=ckpt is not None, init_report=init_report)
    losses = _loop(run, train_set, val_set, card)
    sync_buffers(model, d)
    if d.active:
        record_ranks(out, d, digests(model, d))
    barrier(d)  # the weights and card are written before any rank goes on
    card = read_card(out) if (out / "model.json").is_file() else card
    card["loss_history"] = {"first": losses[:20], "last": losses[-20:]}
    return card


@dataclass
class _Run:
    """One training run's network, optimiser, where it writes and how far it got."""

    model: torch.nn.Module
    ddp: torch.nn.Module  # ``model``, in DistributedDataParallel when several processes
    optim: torch.optim.AdamW
    cfg: ModelConfig
    opts: TrainOptions
    device: torch.device
    d: Dist
    out: Path
    per_epoch: int
    total: int
    step: int = 0
    seconds: float = 0.0
    last_eval: dict | None = None


def _loop(run: _Run, train_set: LabelledSet, val_set: LabelledSet, card: dict) -> list[float]:
    """Train from ``run.step`` to the end (or ``max_steps``): validation, the weights and
    card at each evaluation, checkpoints (rank 0 writes); the losses of these steps."""
    opts, d = run.opts, run.d
    stop = run.total if opts.max_steps is None else min(run.total, opts.max_steps)
    bar = Progress(stop, "train", unit="step", start=run.step) if opts.progress and d.main else None
    ema, losses = None, []
    epochs = math.ceil(run.total / run.per_epoch)  # for the bar: --steps may set the length
    t_last_ckpt = t_run = time.perf_counter()
    seconds_at_start = run.seconds
    run.model.train()
    while run.step < stop:
        epoch = run.step // run.per_epoch
        value = _step(run, train_set)
        run.step += 1
        losses.append(value)
        ema = value if ema is None else 0.95 * ema + 0.05 * value
        run.seconds = seconds_at_start + time.perf_counter() - t_run
        if bar:
            ips = bar.rate * opts.batch_size * d.world
            bar.update(1, f"loss {ema:.3f} {ips:.1f} img/s epoch {epoch + 1}/{epochs}")
        due_eval = run.step % opts.eval_every == 0 or run.step == stop
        if due_eval:
            ev = _validate(run.model, train_set, val_set, run.cfg, opts, run.device, d.main)
            run.last_eval = ev or run.last_eval
            if bar and run.last_eval is not None and len(val_set):
                ev = run.last_eval
                bar.stream.write(
                    f"\nstep {run.step}: val mAP@0.5 {ev['map50']} mAP@[.5:.95] "
                    f"{ev['map50_95']} class accuracy {ev['class_accuracy']}\n"
                )
            card = finish_card(
                card, run.step, run.per_epoch, opts, run.seconds, run.device, run.last_eval
            )
            if d.main:
                _save(run.out, run.model, run.cfg, card, run.device)
        if due_eval or time.perf_counter() - t_last_ckpt > 60 * opts.checkpoint_minutes:
            if d.main:
                _checkpoint(run.out / CHECKPOINT, run, run.step)
            t_last_ckpt = time.perf_counter()
    if bar:
        bar.close(f"loss {ema if ema is not None else float('nan'):.3f}")
    return losses


def _training_data(data_paths: list[str | Path]) -> LabelledSet:
    """The merged datasets, refused without a labelled box (there is nothing to learn)."""
    data = load_datasets(data_paths)
    if not any(not a.ignore for im in data.images for a in im.annotations):
        raise DatasetError(data_paths[0], f"{len(data)} images, no labelled box to train on")
    return data


def _start(
    cfg: ModelConfig, opts: TrainOptions, device: torch.device, ckpt: dict | None
) -> tuple[torch.nn.Module, torch.optim.AdamW, dict | None]:
    """(model, optimiser, pre-training report): initialised from ``torch.manual_seed``
    and ``opts.init``, or restored from the checkpoint with the torch RNG state."""
    torch.manual_seed(opts.seed)
    model = build_model(cfg).to(device)
    model.roi_heads.fg_bg_sampler.positive_fraction = opts.box_positive_fraction
    init_report = None
    if ckpt is None and opts.init:
        inits = [opts.init] if isinstance(opts.init, str) else list(opts.init)
        for path in inits:
            init_report = _init_from(model, cfg, path, opts.reset_head) or init_report
    optim = _optimizer(model, opts)
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        optim.load_state_dict(ckpt["optim"])
        torch.set_rng_state(ckpt["torch_rng"])
    return model, optim, init_report


def _optimizer(model: torch.nn.Module, opts: TrainOptions) -> torch.optim.AdamW:
    """AdamW with the box head in its own group at ``head_lr_scale`` of the rate.

    Adam moves every weight by about lr per step whatever its gradient; in the box head's
    6272-input layer that shifts pre-activations by up to ~10 per step at lr 2e-3 and
    leaves most ReLUs dead (seen: 1.4 % of fc6 active, class scores uniform), so the
    head learns at a tenth of the rate.
    """
    head = [p for n, p in model.named_parameters() if n.startswith("roi_heads.")]
    rest = [p for n, p in model.named_parameters() if not n.startswith("roi_heads.")]
    return torch.optim.AdamW(
        [{"params": rest, "scale": 1.0}, {"params": head, "scale": opts.head_lr_scale}],
        lr=opts.lr,
        weight_decay=opts.weight_decay,
    )


def _step(run: _Run, train_set: LabelledSet) -> float:
    """One optimiser step on step ``run.step``'s batch (epoch order and flips from (seed,
    epoch); this rank's share of it); its weighted loss."""
    opts, cfg = run.opts, run.cfg
    epoch, pos = divmod(run.step, run.per_epoch)
    order, flips = _order(len(train_set), opts.seed, epoch)
    size = opts.batch_size * run.d.world
    idx = rank_slice(list(order[pos * size : (pos + 1) * size]), run.d)
    images, targets = [], []
    for i in idx:
        t, tg = record_tensors(train_set.images[i], cfg.classes, cfg.input_size, bool(flips[i]))
        images.append(t.to(run.device))
        targets.append({k: v.to(run.device) for k, v in tg.items()})
    for g in run.optim.param_groups:
        g["lr"] = opts.lr * g["scale"] * lr_factor(run.step, run.total, opts.warmup_steps)
    loss_dict = run.ddp(images, targets)
    loss = sum(
        v * (opts.cls_weight if k == "loss_classifier" else 1.0) for k, v in loss_dict.items()
    )
    run.optim.zero_grad(set_to_none=True)
    loss.backward()
    # the head's parameters first, as the order was when they were listed here
    params = [p for g in reversed(run.optim.param_groups) for p in g["params"]]
    torch.nn.utils.clip_grad_norm_(params, 10.0)
    run.optim.step()
    return float(loss.detach())


def _save(out: Path, model, cfg: ModelConfig, card: dict, device: torch.device) -> None:
    """The weights (a CPU copy: the model, which DDP may hold, stays where it is) and
    the card with their size."""
    save_weights(out, _on_cpu(model, device), cfg)
    card["weights_bytes"] = (out / WEIGHTS).stat().st_size
    write_card(out, card)


def _on_cpu(model: torch.nn.Module, device: torch.device) -> torch.nn.Module:
    """``model`` itself on the CPU, else a CPU copy (moving a DDP-held model breaks it)."""
    return model if device.type == "cpu" else copy.deepcopy(model).cpu()


def _init_from(model, cfg: ModelConfig, path: str, reset_head: bool) -> dict | None:
    """Load ``opts.init`` (a model folder, model.pt or checkpoint.pt) into ``model``;
    with ``reset_head`` the box head keeps its fresh initialisation.

    Raises:
        ModelCardError: the weights are of other classes or input size.
    """
    p = Path(path)
    if p.is_dir():
        p = p / WEIGHTS
    blob = read_torch_file(p, "picker detector weights")
    state = check_state(p, blob.get("state_dict", blob.get("model")))
    try:
        other = ModelConfig.from_dict(blob["config"])
    except (KeyError, TypeError, ValueError) as e:
        raise ModelCardError(p, f"malformed model config ({e})", key="config") from None
    backbone_only = all(k.startswith("backbone.body.") for k in state)  # of any size
    if not backbone_only and (other.classes, other.input_size) != (cfg.classes, cfg.input_size):
        raise ModelCardError(p, f"initial weights are for {other.classes} {other.input_size}")
    if reset_head:
        state = {k: v for k, v in state.items() if not k.startswith("roi_heads.")}
    # a pre-trained backbone (picker detector pretrain) fills only backbone.body
    result = model.load_state_dict(state, strict=False)
    if result.unexpected_keys:
        raise ModelCardError(p, f"weights do not fit: {result.unexpected_keys[:3]}...")
    return blob.get("pretrain")


def _recalibrate(model, train_set: LabelledSet, cfg: ModelConfig, opts: TrainOptions) -> None:
    """BatchNorm statistics from a fixed sample of training images (the same every time)."""
    n = min(len(train_set), opts.bn_images)
    pick = np.random.default_rng([opts.seed, 7]).permutation(len(train_set))[:n]
    images = [record_tensors(train_set.images[i], cfg.classes, cfg.input_size)[0] for i in pick]
    recalibrate_batchnorm(model, images)


def _validate(
    model, train_set: LabelledSet, val_set: LabelledSet, cfg: ModelConfig, opts, device, main=True
) -> dict | None:
    """BatchNorm statistics recomputed (by every rank, on the same images), then the
    figures on ``val_set`` (None if empty, or not the ``main`` rank)."""
    _recalibrate(model, train_set, cfg, opts)
    if not len(val_set) or not main:
        return None
    preds = predict_records(_on_cpu(model, device), val_set.images, cfg.classes, cfg.input_size)
    res = evaluate(val_set, preds, cfg.classes)
    res["data"] = "validation split"
    return res


def _checkpoint(path: Path, run: _Run, step: int) -> None:
    buf = io.BytesIO()
    torch.save(
        {
            "config": run.cfg.as_dict(),
            "model": run.model.state_dict(),
            "optim": run.optim.state_dict(),
            "step": step,
            "seconds": run.seconds,
            "last_eval": run.last_eval,
            "torch_rng": torch.get_rng_state(),
        },
        buf,
    )
    atomic_write_bytes(path, buf.getvalue())
