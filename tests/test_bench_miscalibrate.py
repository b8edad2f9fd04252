"""``bench align --miscalibrate F``: the hardware is built off the controller's calibration
by exactly the stated amounts, the controller keeps the nominal models, and the bench says so."""

from __future__ import annotations

import math

import numpy as np
import pytest

import picker.bench.align as bench_align_module
from picker.bench.align import bench_align
from picker.bench.miscalibration import (
    JOINT_ZERO_DEG_PER_F,
    MOUNT_DEG_PER_F,
    MOUNT_MM_PER_F,
    Miscalibration,
    miscalibration_rng,
)
from picker.bench.trials import run_trial
from picker.cli import main
from picker.rigs.sim import load_rig_parts, make_rig


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_truth_is_off_by_exactly_the_stated_magnitudes(seed: int) -> None:
    """fx, fy times 1 +- F (one sign), k1, k2 times 1 +- F, the mount 10 F mm / 10 F deg,
    each joint's horn 10 F deg (whole ticks), as the rig built to that truth simulates."""
    F = 0.2
    scene, servo_map, model, camera = load_rig_parts(None, None, None)
    truth = Miscalibration(F).truth(servo_map, camera, miscalibration_rng(seed))
    rig = make_rig(scene, 0, arm=servo_map, truth=truth)
    true_cam = rig.camera.model
    fx, fy = true_cam.K[0, 0] / camera.K[0, 0], true_cam.K[1, 1] / camera.K[1, 1]
    assert fx == pytest.approx(fy) and abs(fx - 1) == pytest.approx(F)
    k = true_cam.dist[:2] / camera.dist[:2]
    assert k[0] == pytest.approx(k[1]) and abs(k[0] - 1) == pytest.approx(F)
    assert np.linalg.norm(truth.mount.translation_mm) == pytest.approx(MOUNT_MM_PER_F * F)
    assert np.linalg.norm(truth.mount.rotation_deg) == pytest.approx(MOUNT_DEG_PER_F * F)
    for s, j in zip(truth.servos, servo_map.joints, strict=True):
        ticks = round(math.radians(JOINT_ZERO_DEG_PER_F * F) / j.tick_rad)
        assert abs(s.offset_ticks) == ticks > 0
    # the controller keeps the nominal parts; the simulated arm reads true angle + offset
    assert np.array_equal(rig.camera_model.K, camera.K)
    assert np.allclose(rig.model.fk(rig.q_home, "camera"), model.fk(rig.q_home, "camera"))
    assert not np.allclose(rig.true_model.fk(rig.q_home, "camera"), model.fk(rig.q_home, "camera"))
    tick = servo_map.joints[0].tick_rad  # a reading is on the tick grid
    offset = np.array(
        [
            abs(s.offset_ticks) * j.tick_rad
            for s, j in zip(truth.servos, servo_map.joints, strict=True)
        ]
    )
    assert np.allclose(np.abs(rig.arm.read_positions() - rig.arm.q_true), offset, atol=tick)


def test_zero_is_the_drawings_and_f_must_be_under_one() -> None:
    _, servo_map, _, camera = load_rig_parts(None, None, None)
    t = Miscalibration(0.0).truth(servo_map, camera, miscalibration_rng(0))
    assert all(s.offset_ticks == 0 for s in t.servos) and not any(t.mount.translation_mm)
    with pytest.raises(ValueError, match="miscalibration F must be in"):
        Miscalibration(1.0)


def test_bench_json_names_the_miscalibration_and_the_trial_keeps_the_nominal_belief(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """One trial at F = 0.2: the JSON's ``miscalibration`` has the magnitudes (and no
    perturbation of the belief beside it); the trial's controller saw the nominal camera
    while the frames came from the true one."""
    rigs = []

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        tr = run_trial(*args, **kwargs)
        rigs.append(tr.rig)
        return tr

    monkeypatch.setattr(bench_align_module, "run_trial", spy)
    r = bench_align(trials=1, seed=0, progress=False, miscalibrate=0.2)
    m = r["miscalibration"]
    assert m["F"] == 0.2 and m["mount_mm"] == 2.0 and m["mount_deg"] == 2.0
    assert m["joint_zero_deg"] == 2.0 and m["focal_relative"] == 0.2
    assert r["perturbation"] == {"intrinsics": 0.0, "mount_m": 0.0, "mount_rad": 0.0}
    assert {"success_rate", "final_rms_px_median", "converge_s_median"} <= set(r)
    _, _, _, camera = load_rig_parts(None, None, None)
    (rig,) = rigs
    assert np.array_equal(rig.camera_model.K, camera.K)
    assert not np.allclose(rig.camera.model.K, camera.K)
    assert rig.truth is not None and rig.truth.path == "bench miscalibration F=0.2"


def test_cli_refuses_f_out_of_range_and_perturb_beside_it(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as e:
        main(["bench", "align", "--miscalibrate", "1.5"])
    assert e.value.code == 2 and "--miscalibrate" in capsys.readouterr().err
    code = main(["servo", "align", "--sim", "--perturb", "--miscalibrate", "0.1"])
    assert code == 2
    assert "--perturb and --miscalibrate" in capsys.readouterr().err
