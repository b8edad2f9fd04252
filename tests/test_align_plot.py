"""The alignment figure (picker.viz.align_plot): labelled axes a reader can use."""

from __future__ import annotations

import numpy as np
import pytest

from picker.visual_servo.align_result import AlignOutcome, AlignResult, AlignStep
from picker.viz.align_plot import error_image, time_ticks


def _result(seconds: float) -> AlignResult:
    ts = np.linspace(0.0, seconds, 50)
    steps = [
        AlignStep(10.0 + t, np.zeros((4, 2)), 30.0 * np.exp(-t), np.zeros(4), np.zeros(4))
        for t in ts
    ]
    return AlignResult(AlignOutcome.ALIGNED, "", np.zeros((4, 2)), steps, 10.0, 10.0 + seconds)


def test_time_axis_is_labelled_below_its_tick_numbers() -> None:
    img = error_image(_result(3.0))
    h, w = img.shape[:2]
    band = img[h - 18 : h - 2, 60 : w - 20]  # under the tick numbers (baseline h - 24)
    assert (band.min(axis=2) < 128).sum() > 100  # the words "time ... [s]" are drawn there


@pytest.mark.parametrize("t_max", [0.3, 2.0, 3.2, 9.9, 31.0, 250.0])
def test_time_ticks_stay_readable(t_max: float) -> None:
    """Few enough ticks not to overlap, evenly spaced, covering the whole axis from 0."""
    ticks = time_ticks(t_max)
    assert 2 <= len(ticks) <= 6
    assert ticks[0] == 0.0 and ticks[-1] <= t_max + 1e-9
    steps = np.diff(ticks)
    np.testing.assert_allclose(steps, steps[0])
    assert t_max - ticks[-1] < steps[0]
