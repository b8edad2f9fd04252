"""Fault drills of the simulated rigs (picker.rigs.drills) and the soak's injector
(picker.bench.faults): each fault reaches the task the way the real one would."""

from __future__ import annotations

import numpy as np
import pytest

from picker.bench.faults import FAULT_KINDS, FaultInjector, FaultPlan
from picker.errors import PickerError, ServoAlarm
from picker.fiducials import extract_blobs, group_squares, load_config
from picker.rigs.sim import make_rig
from picker.rigs.truth_detector import TruthDetector
from picker.task.config import Table
from picker.task.launch import make_request
from picker.task.machine import PickAndPlace
from picker.task.watchdog import FreshFrames, StaleCameraError


def _task(rig, listener):
    table = Table.from_scene(rig.scene)
    req = make_request(table, None, None, None)
    return PickAndPlace(rig, TruthDetector(rig.camera), table, req, listener=listener)


class TestSimDrills:
    def test_servo_alarm_strikes_mid_move_then_clears(self) -> None:
        rig = make_rig(None, 1)
        q_far = rig.q_home.copy()
        q_far[0] += 0.8
        t0 = rig.clock.now()
        rig.drills.servo_alarm(2, 0.3)
        with pytest.raises(ServoAlarm, match="servo 2"):
            rig.arm.move_to(q_far, timeout=5.0)
        assert rig.clock.now() - t0 == pytest.approx(0.3, abs=0.05)
        assert abs(rig.arm.read_positions()[0] - q_far[0]) > 0.1  # stopped on the way
        rig.drills.clear()
        rig.arm.enable()
        np.testing.assert_allclose(rig.arm.move_to(q_far, timeout=5.0), q_far, atol=0.02)

    def test_frozen_camera_trips_the_watchdog_until_replugged(self) -> None:
        rig = make_rig(None, 1)
        cam = FreshFrames(rig.camera, rig.clock, 0.2)
        cam.read()
        rig.drills.freeze_camera()
        first = rig.camera.read()
        rig.clock.sleep(0.05)
        assert rig.camera.read().index == first.index
        with pytest.raises(StaleCameraError):
            for _ in range(20):
                rig.clock.sleep(0.05)
                cam.read()
        rig.drills.freeze_camera(False)
        assert rig.camera.read().index > first.index

    def test_covered_fiducials_hide_every_square(self) -> None:
        rig = make_rig(None, 1)
        cfg = load_config()

        def squares() -> int:
            img = rig.camera.read().image
            return len(group_squares(extract_blobs(img, cfg, camera=rig.camera_model), cfg))

        assert squares() >= 1
        rig.drills.cover_fiducials()
        assert squares() == 0
        rig.drills.cover_fiducials(False)
        assert squares() >= 1

    def test_the_sim_arm_has_no_port_to_lose(self) -> None:
        with pytest.raises(PickerError, match="no serial port"):
            make_rig(None, 1).drills.drop_port(1.0)


class TestInjector:
    def test_fires_once_on_a_state_of_its_kind_after_its_count(self) -> None:
        rig = make_rig(None, 1)
        inj = FaultInjector(rig, FaultPlan("knocked_block", 10, 1.0, 1))
        report = _task(rig, inj).run()
        assert inj.fired_in == "TRANSPORT"
        assert sum("dropped" in e for e in report.events) == 1
        assert report.state == "DONE"

    def test_servo_alarm_ends_the_run_in_fault(self) -> None:
        rig = make_rig(None, 1)
        inj = FaultInjector(rig, FaultPlan("servo_alarm", 5, 0.2, 3))
        report = _task(rig, inj).run()
        assert report.state == "FAULT" and "overload" in report.reason
        assert not rig.arm.is_moving()

    def test_every_kind_can_be_drawn(self) -> None:
        rig = make_rig(None, 1)
        rng = np.random.default_rng(0)
        for kind in FAULT_KINDS:
            p = FaultPlan.draw(kind, rig, rng)
            assert p.kind == kind and 3 <= p.after < 60
            assert p.servo_id in {j.id for j in rig.servo_map.joints}
        with pytest.raises(ValueError, match="unknown fault"):
            FaultPlan.draw("gremlins", rig, rng)


def test_lost_port_on_hil_ends_in_a_report_not_a_traceback(tmp_path) -> None:
    """The USB adapter unplugged mid-run: FAULT naming the port, the rig's close (which
    cannot send the stop) does not lose the report, and a new rig on a new port works."""
    from picker.rigs.hil import make_hil_rig
    from picker.task.launch import EXIT_FAULT, run_task

    rig = make_hil_rig(None, 1)
    table = Table.from_scene(rig.scene)
    inj = FaultInjector(rig, FaultPlan("port_lost", 1, 2.0, 1))
    res = run_task(
        rig, table, make_request(table, None, None, None), "truth", listener=inj,
        report_path=tmp_path / "r.json",
    )  # fmt: skip
    assert inj.fired_in == "SURVEY"
    assert res.report.state == "FAULT" and res.exit_code == EXIT_FAULT
    assert "lost" in res.report.reason and rig.emulator.port in res.report.reason
    assert (tmp_path / "r.json").exists()


@pytest.mark.parametrize("hil", [False, True])
def test_watch_joints_sees_where_the_arm_really_goes(hil: bool) -> None:
    """The soak's witness: the true joint angles at every step of the move, ending at the
    goal (sim: the sim clock's steps; HIL: the emulated servos' motion steps)."""
    from picker.rigs.hil import make_hil_rig

    rig = make_hil_rig(None, 1) if hil else make_rig(None, 1)
    with rig:
        seen: list[np.ndarray] = []
        rig.drills.watch_joints(lambda q: seen.append(np.array(q)))
        q = rig.q_home.copy()
        q[0] += 0.3
        rig.arm.move_to(q, timeout=5.0)
        assert len(seen) > 10
        waist = [s[0] for s in seen]
        assert min(waist) < rig.q_home[0] + 0.1 and max(waist) > q[0] - 0.02
        np.testing.assert_allclose(seen[-1], q, atol=0.02)
