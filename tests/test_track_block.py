"""``picker bench track --target block``: the arm's camera tracks one block on a moving table
with the task's tracking aligner; the Kalman law's steady-state error is a fraction of the
proportional law's lag; options of the other target, a still table and a belt run past its
end stop are one-line errors."""

from __future__ import annotations

import json

import pytest

from picker.cli import main


def test_kalman_tracks_a_turning_block_far_closer_than_the_proportional_law(capsys) -> None:
    """arm4 over a block on sim/turntable.toml moving at 1 cm/s, 2 s: the proportional law
    lags by about (1/lambda) ds/dt (f v / (Z lambda): 683 px x 0.01 / (0.23 x 3), some
    10 px); the Kalman law's feed-forward removes most of it."""
    argv = ["bench", "track", "--target", "block", "--law", "kalman", "--trials", "1"]
    assert main([*argv, "--duration", "2", "--arm", "arm4"]) == 0
    r = json.loads(capsys.readouterr().out)
    for key in ("tracking_rms_px", "lag_px", "success_rate", "baseline_lag_px", "lag_ratio"):
        assert key in r
    assert r["target"] == "block" and r["table"] == "turntable" and r["arm"] == "arm4"
    assert r["law"] == "kalman" and r["speed_m_s"] == 0.01
    assert r["baseline_lag_px"] > 4.0  # the proportional law's lag is there to remove
    assert r["lag_px"] < 0.3 * r["baseline_lag_px"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--target", "block", "--scene", "default.toml"], "the table stands still"),
        (["--target", "block", "--ki", "1.0"], "without --scenario or --ki"),
        (["--scene", "turntable.toml"], "--scene is for --target block"),
        (["--duration", "3"], "--duration is for --target block"),
        (["--target", "block", "--speed", "0"], "needs 0 < V"),
        (
            ["--target", "block", "--scene", "belt.toml", "--speed", "0.05", "--duration", "5"],
            "past the belt's end stop",
        ),
    ],
)
def test_bench_track_block_bad_options_are_one_line_errors(
    argv: list[str], message: str, capsys
) -> None:
    assert main(["bench", "track", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error: " in err and message in err, err
