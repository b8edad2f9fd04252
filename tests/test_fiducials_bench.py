"""``picker bench fiducials``: its JSON, the border/centre split and the baseline."""

from __future__ import annotations

import json

import numpy as np
import pytest

from picker.bench.fiducials import bench_fiducials, in_border
from picker.cli import main

OLD_KEYS = {
    "frames",
    "extract_ms_median",
    "extract_ms_p95",
    "centroid_rms_px",
    "centroid_max_px",
    "detected_fraction",
    "fiducials",
    "unmatched_blobs",
    "centroid",
}
NEW_KEYS = {
    "centroid_rms_px_centre",
    "centroid_rms_px_border",
    "baseline_ms_median",
    "extract_ratio",
}


def test_cli_json_has_old_and_new_keys(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "fiducials", "--frames", "6", "--seed", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= OLD_KEYS | NEW_KEYS
    assert out["frames"] == 6 and out["undistort"] is True
    assert out["fiducials"] > 40 and out["detected_fraction"] > 0.95
    assert out["unmatched_blobs"] == 0
    # corrected centroids: a few hundredths of a pixel in both regions
    assert 0 < out["centroid_rms_px_centre"] < 0.08
    assert 0 < out["centroid_rms_px_border"] < 0.08
    assert out["centroid_rms_px"] <= out["centroid_max_px"] < 0.3
    lo, hi = sorted([out["centroid_rms_px_centre"], out["centroid_rms_px_border"]])
    assert lo - 1e-4 <= out["centroid_rms_px"] <= hi + 1e-4  # the whole is between its parts
    assert 0 < out["baseline_ms_median"] < 100
    ratio = out["extract_ms_median"] / out["baseline_ms_median"]
    assert out["extract_ratio"] == pytest.approx(ratio, abs=2e-3)
    assert 0.2 < out["extract_ratio"] < 20


def test_correction_shows_in_the_border_figure() -> None:
    """The same frames without the camera model: the border RMS is what the correction
    removes (0.108 px against 0.036 px over 200 frames; here a few frames)."""
    plain = bench_fiducials(frames=8, seed=0, undistort=False)
    fixed = bench_fiducials(frames=8, seed=0)
    assert plain["undistort"] is False
    assert plain["fiducials"] == fixed["fiducials"]  # same frames, same truth
    assert fixed["centroid_rms_px_border"] < 0.6 * plain["centroid_rms_px_border"]
    assert fixed["centroid_max_px"] < plain["centroid_max_px"]
    assert fixed["detected_fraction"] >= plain["detected_fraction"]


def test_in_border_is_the_outer_fifth() -> None:
    W, H = 640, 480
    px = np.array(
        [[128.0, 240.0], [127.9, 240.0], [512.0, 240.0], [512.1, 240.0], [320, 96], [320, 95.9]]
    )
    np.testing.assert_array_equal(in_border(px, W, H), [False, True, False, True, False, True])
    np.testing.assert_array_equal(in_border(np.array([[320.0, 384.1]]), W, H), [True])
