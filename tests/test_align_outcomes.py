"""Every typed alignment outcome, provoked on the simulated rig; and PBVS selectable."""

from __future__ import annotations

import json

import numpy as np
import pytest

from picker.bench.trials import align_config, run_trial
from picker.cli import main
from picker.rigs.sim import make_rig
from picker.visual_servo.align import AlignConfig, Aligner, AlignError, AlignOutcome


def test_aligned() -> None:
    tr = run_trial(3, arm="arm4")
    assert tr.result.outcome is AlignOutcome.ALIGNED
    assert tr.result.converged and tr.true_final_rms_px <= 0.5


def test_timeout() -> None:
    tr = run_trial(3, arm="arm4", config=align_config(timeout_s=0.3))
    assert tr.result.outcome is AlignOutcome.TIMEOUT
    assert not tr.result.converged
    assert 0.3 <= tr.result.duration_s <= 0.3 + 2 * AlignConfig.dt


def test_unreachable_desired_pose() -> None:
    """s* asked for 2 m above the block: no pose of a desktop arm shows the block so."""
    tr = run_trial(3, arm="arm5", config=align_config(height=2.0, min_height=1.9))
    assert tr.result.outcome is AlignOutcome.UNREACHABLE
    assert "no reachable desired pose" in tr.result.reason
    assert tr.result.steps == []  # nothing was commanded


def test_left_the_image() -> None:
    """A measurement far outside the image (past the lens model's fold) ends the run."""
    rig = make_rig(seed=3)
    calls = [0]

    def measure(px: np.ndarray) -> np.ndarray:
        calls[0] += 1
        return px + [5000.0, 0.0] if calls[0] > 3 else px

    r = Aligner.from_rig(rig, align_config(rig.scene), measure=measure).run()
    assert r.outcome is AlignOutcome.LEFT_IMAGE
    assert len(r.steps) == 3


def test_lost_when_the_fiducials_vanish() -> None:
    rig = make_rig(seed=3)
    seen = [0]

    def blank(frame) -> None:
        seen[0] += 1
        if seen[0] > 4:
            frame.image[:] = 90  # the camera sees a grey card

    r = Aligner.from_rig(rig, align_config(rig.scene), on_frame=blank).run()
    assert r.outcome is AlignOutcome.LOST
    assert r.reason.startswith("corners [0, 1, 2, 3] missing for")
    assert r.steps[-1].error_rms_px == np.inf


def test_nothing_to_align_on_raises() -> None:
    rig = make_rig(seed=3)
    rig.world.blocks.clear()
    with pytest.raises(AlignError, match="no complete fiducial square"):
        Aligner.from_rig(rig, align_config(rig.scene)).run()


@pytest.mark.parametrize("arm", ["arm4", "arm5"])
def test_pbvs_converges(arm: str) -> None:
    tr = run_trial(3, arm=arm, config=align_config(law="pbvs"))
    assert tr.result.outcome is AlignOutcome.ALIGNED, tr.result.reason
    assert tr.true_final_rms_px <= 0.5


def test_pbvs_on_four_joints_puts_position_first() -> None:
    """bench align --law pbvs, arm4 seed 0 (0.3 px noise, perturbed models): with metres
    and radians weighed one for one the 4 joints stalled 9.6 px off the block until the
    10 s timeout; with the rotation rows at PBVS_ROTATION_WEIGHT_M it aligns."""
    from picker.bench.align import bench_trial

    tr = bench_trial(0, "arm4", align_config(law="pbvs"))
    try:
        assert tr.result.outcome is AlignOutcome.ALIGNED, tr.result.reason
        assert tr.result.duration_s < 3.0
        assert tr.true_final_rms_px < 0.5
    finally:
        tr.rig.close()


def test_law_is_validated() -> None:
    with pytest.raises(ValueError, match="unknown alignment law 'vbs'"):
        align_config(law="vbs")


def test_cli_law_pbvs(tmp_path, capsys) -> None:
    out = tmp_path / "a.png"
    code = main(
        ["servo", "align", "--sim", "--seed", "3", "--law", "pbvs", "--out", str(out), "--json"]
    )
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0 and r["outcome"] == "aligned"
