"""The model card beside the weights: ``NAME/model.json`` (machine-readable) and
``NAME/README.md`` (the same for people), and the weights file ``NAME/model.pt``.

The weights file also carries the model config; :func:`check_card` refuses weights whose
classes or input size differ from their card's.
"""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path
from pickle import UnpicklingError
from typing import Any

import torch

from picker.detection.errors import ModelCardError
from picker.detection.model import ModelConfig
from picker.fileio import atomic_write_bytes, atomic_write_text

CARD = "model.json"
WEIGHTS = "model.pt"
README = "README.md"


def save_weights(folder: str | Path, model: torch.nn.Module, cfg: ModelConfig) -> Path:
    """Write the float32 state dict with its config (atomic)."""
    buf = io.BytesIO()
    torch.save({"config": cfg.as_dict(), "state_dict": model.state_dict()}, buf)
    path = Path(folder) / WEIGHTS
    atomic_write_bytes(path, buf.getvalue())
    return path


def read_torch_file(path: Path, what: str) -> dict[str, Any]:
    """The dict stored in a torch file, loaded tensors-only (nothing in it is executed).

    Args:
        path: the file.
        what: how messages name it ("picker detector weights").

    Raises:
        ModelCardError: missing, empty, damaged, not a torch file, or not a dict; the
            message names the file and the problem in one line (never torch's advice to
            load untrusted files with ``weights_only=False``).
    """
    if not path.is_file():
        raise ModelCardError(path, f"no {what} file")
    size = path.stat().st_size
    if size == 0:
        raise ModelCardError(path, f"empty file (0 bytes), not a {what} file")
    try:
        with warnings.catch_warnings():  # torch warns about pickle protocols it meets
            warnings.simplefilter("ignore")
            blob = torch.load(path, map_location="cpu", weights_only=True)
    except UnpicklingError:
        raise ModelCardError(
            path, f"not a {what} file ({size} bytes): not a torch file of tensors and numbers"
        ) from None
    except (RuntimeError, OSError):  # torch's zip reader: a cut-short or overwritten archive
        raise ModelCardError(
            path, f"not a {what} file ({size} bytes): a damaged or truncated torch archive"
        ) from None
    except (EOFError, KeyError, ValueError, TypeError, OverflowError, IndexError):
        raise ModelCardError(path, f"not a {what} file ({size} bytes): not a torch file") from None
    if not isinstance(blob, dict):
        raise ModelCardError(path, f"not a {what} file: holds a {type(blob).__name__}, not a dict")
    return blob


def check_state(path: Path, state: Any, key: str = "state_dict") -> dict[str, torch.Tensor]:
    """A state dict's tensors, refused where one holds NaN or infinity (a diverged or
    damaged training: its detections would be garbage, or NMS fails on NaN boxes).

    Raises:
        ModelCardError: not a dict of tensors, or a non-finite tensor (named).
    """
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise ModelCardError(path, "expected a dict of named tensors", key=key)
    for name, t in state.items():
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            bad = int((~torch.isfinite(t)).sum())
            raise ModelCardError(
                path, f"tensor {name} holds {bad} NaN or infinite values of {t.numel()}", key=key
            )
    return state


def load_weights(folder: str | Path) -> tuple[ModelConfig, dict[str, torch.Tensor]]:
    """(config, state dict) of a weights file.

    Raises:
        ModelCardError: missing, unreadable, a config of the wrong shape, or weights that
            are not finite.
    """
    path = Path(folder) / WEIGHTS if Path(folder).is_dir() else Path(folder)
    what = "picker detector weights"
    blob = read_torch_file(path, what)
    if "config" not in blob or "state_dict" not in blob:
        raise ModelCardError(path, f"not a {what} file: no config and state_dict in it")
    try:
        cfg = ModelConfig.from_dict(blob["config"])
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as e:
        raise ModelCardError(
            path, f"malformed model config ({type(e).__name__}: {e})", key="config"
        ) from None
    return cfg, check_state(path, blob["state_dict"])


def write_card(folder: str | Path, card: dict[str, Any], backup: bool = False) -> Path | None:
    """Write ``model.json`` and ``README.md`` (atomic).

    Args:
        folder: the model folder.
        card: the card.
        backup: keep the previous files as ``model.json.bak`` and ``README.md.bak``.

    Returns:
        The backup of ``model.json`` when one was made.
    """
    folder = Path(folder)
    bak = atomic_write_text(folder / CARD, json.dumps(card, indent=2) + "\n", backup=backup)
    atomic_write_text(folder / README, render_readme(card), backup=backup)
    return bak


def read_card(folder: str | Path) -> dict[str, Any]:
    """The ``model.json`` of a model folder.

    Raises:
        ModelCardError: missing, not UTF-8 JSON, not an object, or without a list of class
            names and an input size of two positive integers.
    """
    path = Path(folder) / CARD
    try:
        card = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ModelCardError(path, "no model card beside the weights") from None
    except UnicodeDecodeError as e:
        raise ModelCardError(path, f"not UTF-8 text (byte {e.start}: {e.reason})") from None
    except json.JSONDecodeError as e:
        raise ModelCardError(path, f"not valid JSON: {e}") from None
    except OSError as e:
        raise ModelCardError(path, f"cannot read: {e.strerror or e}") from None
    if not isinstance(card, dict):
        raise ModelCardError(path, f"expected a JSON object, got {type(card).__name__}")
    for key in ("classes", "input_size"):
        if key not in card:
            raise ModelCardError(path, "missing", key=key)
    classes, size = card["classes"], card["input_size"]
    if (
        not isinstance(classes, list)
        or not classes
        or not all(isinstance(c, str) and c for c in classes)
        or len(set(classes)) != len(classes)
    ):
        raise ModelCardError(
            path, f"expected a list of distinct class names, got {classes!r}", key="classes"
        )
    if not (
        isinstance(size, list)
        and len(size) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)
    ):
        raise ModelCardError(
            path,
            f"expected [width, height] in px (positive integers), got {size!r}",
            key="input_size",
        )
    return card


def check_card(folder: str | Path, cfg: ModelConfig, card: dict[str, Any]) -> None:
    """Refuse weights whose classes or input size are not their card's.

    Raises:
        ModelCardError: naming the card, the field, and both values.
    """
    path = Path(folder) / CARD
    if list(card["classes"]) != list(cfg.classes):
        raise ModelCardError(
            path,
            f"card says classes {list(card['classes'])} but the weights have {list(cfg.classes)}",
            key="classes",
        )
    if [int(v) for v in card["input_size"]] != list(cfg.input_size):
        raise ModelCardError(
            path,
            f"card says input size {card['input_size']} but the weights take "
            f"{list(cfg.input_size)}",
            key="input_size",
        )


def _intro(card: dict[str, Any]) -> str:
    """What the network is and how it was trained, in one paragraph."""
    if card.get("teach"):
        how = (
            f"fine-tuned by `picker detector teach` from `{card['teach'].get('from')}` on "
            "renders of the scene's own blocks (and frames the arm labelled, where listed)"
        )
    else:
        how = (
            "trained from random initialisation on this project's own synthetic images by "
            "`picker detector train` (and `picker detector pretrain` where the card says so)"
        )
    return (
        f"Faster R-CNN (torchvision) on a MobileNetV3-small FPN, {how}; no downloaded "
        "weights. It finds the blocks; where the card has a class stage, that names them."
    )


def _one_command(card: dict[str, Any]) -> list[str]:
    """The lines naming the single command that made the model (teach or the recipe)."""
    if not card.get("command"):
        return []
    lines = [f"Made by one command: `{card['command']}`"]
    for c in card.get("history", [])[1:]:
        lines.append(f"(resumed with `{c}`)")
    t = card.get("teach") or card.get("recipe") or {}
    dist = (card.get("training") or {}).get("distributed")
    if t:
        stages = ", ".join(
            f"{name} {r['steps']} steps" if "steps" in r else name
            for name, r in (t.get("stages") or {}).items()
        )
        lines.append(
            f"(stages: {stages}; {t.get('seconds', 0) / 60:.1f} min in all, "
            f"{t.get('seconds_this_run', 0) / 60:.1f} in its last run, on {t.get('hardware')}"
            + (f" x {dist['world_size']} processes ({dist['backend']})" if dist else "")
            + (
                f"; fine-tuned from `{t['from']}`, classes {t.get('from_classes')}"
                if "from" in t
                else ""
            )
            + ")"
        )
    if card.get("recipe") and "classifier" in (card["recipe"].get("stages") or {}):
        lines.append(
            "The class stage, not the box head, names the blocks: the box head's 7x7 RoI "
            "features at stride 16-32 are too coarse for the glyphs (class-agnostic, the "
            "detector found the blocks at AP@0.5 0.998 but its box head named 88 % right)."
        )
    return [*lines, ""]


def _detector_stage(tr: dict[str, Any]) -> list[str]:
    """The recipe's weights are the refine stage's: the detector stage they came from."""
    det = tr.get("detector_stage")
    if not det:
        return []
    return [
        f"- refined from the detector stage: {det.get('steps')} steps, "
        f"{det.get('epochs_done')} epochs, {det.get('images_seen')} images, "
        f"{det.get('seconds', 0) / 60:.1f} min"
    ]


def _evaluation(card: dict[str, Any]) -> list[str]:
    """The card's evaluation section: the figures, and the commands that remake them."""
    ev = card.get("evaluation") or {}
    lines = ["", "## Evaluation", ""]
    if ev:
        lines.append(f"On `{ev.get('data')}` ({ev.get('images')} images, {ev.get('boxes')} boxes):")
        lines.append("")
        # how to remake the figures: the held-out render, then the evaluation itself
        lines += [
            f"- data: `{d['command']}`" for d in ev.get("data_info") or [] if d.get("command")
        ]
        if ev.get("data") and ev.get("weights"):
            lines.append(
                f"- evaluated by: `picker detector eval --weights {ev['weights']} "
                f"--data {ev['data']} --record`"
            )
        lines.append(f"- mAP@0.5: {ev.get('map50')}")
        lines.append(f"- mAP@[.5:.95]: {ev.get('map50_95')}")
        lines.append(f"- class accuracy of matched boxes: {ev.get('class_accuracy')}")
        for c, ap in (ev.get("per_class_ap") or {}).items():
            lines.append(f"- AP@0.5 {c}: {ap}")
    else:
        lines.append("(not evaluated yet)")
    for extra in card.get("evaluations", []):
        lines.append("")
        lines.append(
            f"Also on `{extra.get('data')}`{extra.get('note', '')}: mAP@0.5 "
            f"{extra.get('map50')}, mAP@[.5:.95] {extra.get('map50_95')}, class accuracy "
            f"{extra.get('class_accuracy')}"
        )
    return lines


def render_readme(card: dict[str, Any]) -> str:
    """The human-readable card."""
    tr = card.get("training", {})
    lines = [
        f"# {card.get('name', 'detector')}: picker block detector",
        "",
        _intro(card),
        "",
        f"- classes: {', '.join(card['classes'])}",
        f"- input size: {card['input_size'][0]}x{card['input_size'][1]} px "
        "(frames are resized to it; boxes come back in frame pixels)",
        f"- weights: `{WEIGHTS}` ({card.get('weights_bytes', '?')} bytes, "
        f"{card.get('parameters', '?')} parameters)",
        "",
        "## How it was made",
        "",
        *_one_command(card),
    ]
    for d in card.get("data", []):
        if d.get("command"):
            lines.append(f"- data (seed {d.get('seed')}, {d.get('n')} images): `{d['command']}`")
        else:
            lines.append(f"- data: {d.get('path')}")
    if tr:
        lines += [
            f"- weights: `{tr.get('command')}` (seed {tr.get('seed')})",
            *[f"- resumed with: `{c}`" for c in tr.get("resumed_with", [])],
            f"- training: {tr.get('steps')} steps, {tr.get('epochs_done')} epochs, "
            f"{tr.get('images_seen')} images, {tr.get('seconds', 0) / 60:.1f} min on "
            f"{tr.get('hardware')}",
        ]
        lines += _detector_stage(tr)
    cls = card.get("classifier")
    if cls:
        c = cls.get("config", {})
        lines += [
            "",
            f"Class stage (`classifier.pt`, {cls.get('weights_bytes', '?')} bytes): a crop "
            f"classifier that names each detected box from a {c.get('crop')} px crop of it "
            "(see `picker/detection/classifier.py`).",
            "",
            *[
                f"- data (seed {d.get('seed')}, {d.get('n')} images): `{d.get('command')}`"
                for d in cls.get("data", [])
            ],
            f"- weights: `{cls.get('command')}` (seed {cls.get('seed')})",
            f"- training: {cls.get('steps')} steps of {cls.get('batch_size')} crops, "
            f"{cls.get('crops_train')} labelled boxes, {cls.get('seconds', 0) / 60:.1f} min on "
            f"{cls.get('hardware')}; validation accuracy {cls.get('val_accuracy')} on "
            f"{cls.get('crops_val')} boxes",
        ]
    history = card.get("history") or []
    if history and not card.get("command"):
        lines += ["", "The full chain of commands, in order:", ""]
        lines += [f"{i + 1}. `{c}`" for i, c in enumerate(history)]
    if card.get("training_note"):
        lines += ["", str(card["training_note"])]
    lines += _evaluation(card)
    return "\n".join(lines) + "\n"
