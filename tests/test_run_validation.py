"""``picker run`` checks every request, file and destination before the rig opens (on the
real arm: before the port opens and torque comes on), and holds the rig in a ``with`` so
that the servo map's ``on_stop`` runs on every way out.

The real-arm path runs on what stands in for hardware here (as in test_rigs_real.py): the
driver on the emulated servo bus's pseudo-terminal, the OpenCV camera replaying a folder of
rendered frames.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import cv2
import pytest

from picker.cli import main
from picker.dynamixel.servo_map import load_servo_map
from picker.paths import data_path
from picker.rigs.sim import make_rig
from picker.sim.servo_bus import ServoBusEmulator

INTRINSICS = str(data_path("calibration", "sim_camera.yaml"))


@pytest.fixture
def session(tmp_path: Path) -> Path:
    rig = make_rig(None, 1)
    folder = tmp_path / "session"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"frame{i:04d}.png"), rig.camera.read().image)
    return folder


@pytest.fixture
def bus():
    emu = ServoBusEmulator(load_servo_map(data_path("hardware", "arm4.toml"))).start()
    emu.step(0.0)
    yield emu
    emu.stop()


def _err(argv: list[str], capsys) -> tuple[int, str]:
    code = main(argv)
    return code, capsys.readouterr().err


@pytest.mark.parametrize(
    "extra, expected",
    [
        (["--only", "dragon"], "--only: unknown class 'dragon'"),
        (["--sort", "cat=attic"], "--sort: unknown bin 'attic'"),
        (["--detector", "nonexistent"], "nonexistent"),
    ],
)
def test_a_bad_request_is_refused_before_the_port_or_camera_opens(extra, expected, capsys):
    """A port and a camera that do not exist: the error is about the request, so neither
    was tried."""
    argv = ["run", "--port", "/dev/ttyNOPE", "--camera", "7", "--intrinsics", INTRINSICS]
    code, err = _err([*argv, *extra], capsys)
    assert code == 2
    assert expected in err, err
    assert "ttyNOPE" not in err and "camera" not in err.lower().replace(INTRINSICS, "")


def test_a_bad_only_never_speaks_to_the_arm(session: Path, bus, capsys) -> None:
    """On a port that answers (the emulated bus) and a camera that reads: ``--only dragon``
    is refused and not one packet reached the servos (no torque came on)."""
    argv = ["run", "--port", bus.port, "--camera", str(session), "--intrinsics", INTRINSICS]
    code, err = _err([*argv, "--only", "dragon"], capsys)
    assert code == 2 and "--only: unknown class 'dragon'" in err, err
    assert bus.stats["packets_in"] == 0


def test_the_rig_is_closed_when_the_task_raises(session: Path, bus, monkeypatch) -> None:
    """A bug in the task (not a PickerError): the port is closed and the arm stopped."""
    import picker.rigs.real as real
    from picker.task import launch
    from picker.task.machine import PickAndPlace

    opened = []
    make = real.make_real_rig

    def spy(*a, **kw):
        opened.append(make(*a, **kw))
        return opened[-1]

    def bug(self):
        raise RuntimeError("a bug in the task")

    monkeypatch.setattr(real, "make_real_rig", spy)
    monkeypatch.setattr(PickAndPlace, "run", bug)
    no_detector = SimpleNamespace(classes=())  # never asked: the task raises first
    monkeypatch.setattr(launch, "load_detector", lambda spec, rig=None: no_detector)
    argv = ["run", "--port", bus.port, "--camera", str(session), "--intrinsics", INTRINSICS]
    with pytest.raises(RuntimeError, match="a bug in the task"):
        main(argv)
    assert opened and not opened[0].arm.bus.is_open
    assert bus.stats["packets_in"] > 0  # it did open: the arm was enabled, then stopped


def test_a_detector_that_cannot_name_the_scenes_classes_is_refused(capsys):
    """The scene's blocks are photos the shipped detector never saw: every block would be
    'not requested' and the run would exit 0 having placed nothing ("0 of 0")."""
    scene = str(Path(__file__).parent / "data" / "faces" / "scene.toml")
    code, err = _err(["run", "--sim", "--scene", scene, "--seed", "1"], capsys)
    assert code == 2
    assert "detector blocks does not know astronaut, camera, chelsea, rocket" in err
    assert "it knows cat" in err and "Traceback" not in err
    # --only a class it does know passes the check (the run itself then goes ahead)
    from picker.task import launch
    from picker.task.config import Request

    det = launch.load_detector("blocks")
    launch.check_detector_classes(det, Request(sort={"cat": "cat bin"}), "blocks")
    with pytest.raises(Exception, match="does not know rocket"):
        launch.check_detector_classes(
            det, Request(sort={"cat": "cat bin", "rocket": "r"}, only="rocket"), "blocks"
        )
