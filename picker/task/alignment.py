"""The task's alignment on one block: its servo settings, when a result is good enough to
grasp from, and its figure."""

from __future__ import annotations

from pathlib import Path

from picker.task.config import Table, TaskConfig
from picker.visual_servo.align import AlignConfig, AlignOutcome, AlignResult


def task_align_config(table: Table, cfg: TaskConfig) -> AlignConfig:
    """The aligner's settings for the task: the table's fiducial square, the task's
    tolerance [px] and law, and lost frames held for ``cfg.reacquire_s`` before giving up."""
    return AlignConfig(
        square_side=table.square_side,
        lost_frames_max=max(1, round(cfg.reacquire_s / AlignConfig.dt)),
        tol_px=cfg.align_tol_px,
        law=cfg.align_law,
    )


def near_enough(r: AlignResult, tol_px: float) -> bool:
    """A timed-out alignment within twice the tolerance still grasps: the grasp needs a
    millimetre, not the last tenth of a pixel (1 px is 0.35 mm at 0.24 m)."""
    return r.outcome is AlignOutcome.TIMEOUT and r.final_error_px <= 2 * tol_px


def save_figure(folder: Path, block: str, attempt: int, r: AlignResult, tol_px: float) -> str:
    """The alignment's PNG (``align_<block>_<attempt>.png`` in ``folder``); its path."""
    from picker.viz.align_plot import save_alignment_png

    return str(save_alignment_png(r, folder / f"align_{block}_{attempt}.png", tol_px))
