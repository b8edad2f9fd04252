"""The calibration check's RMS bars are numbered like the files (img7.png: 7), not by
their place among the images that had a board (a skipped image shifted every later bar)."""

from __future__ import annotations

import numpy as np

from picker.calibration.check import CheckReport, CheckView, bar_labels


def _view(name: str, found: bool) -> CheckView:
    pts = np.zeros((4, 2)) if found else None
    return CheckView(name, detected_px=pts, reprojected_px=pts, rms_px=0.1 if found else np.nan)


def test_bars_carry_the_files_numbers() -> None:
    report = CheckReport(
        views=[_view("img1.png", True), _view("img2.png", False), _view("img10.png", True)]
    )
    assert bar_labels(report) == ["1", "10"]


def test_names_without_a_number_count_from_one_in_the_folder() -> None:
    report = CheckReport(
        views=[_view("left.png", False), _view("right.png", True), _view("view003.png", True)]
    )
    assert bar_labels(report) == ["2", "3"]
