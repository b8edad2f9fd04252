"""One rig file (``rigs/NAME/rig.toml``, picker.rigs.spec): the example rigs load and run;
every kind of missing, mismatched or stale file is refused before the rig opens (before
torque comes on), naming the rig file and its key; paths are relative to the rig file; flags
given beside ``--rig`` override its entries.
"""

from __future__ import annotations

import json
import os
import shutil
from argparse import Namespace
from pathlib import Path

import cv2
import pytest

from picker.cli import main
from picker.cli._rig_args import rig_spec
from picker.dynamixel.servo_map import load_servo_map
from picker.errors import ConfigError
from picker.paths import data_path, data_root
from picker.rigs.checks import check_rig
from picker.rigs.spec import load_rig_spec
from picker.sim.servo_bus import ServoBusEmulator

RIGS = data_root() / "rigs"
SIM_ARM4 = RIGS / "sim_arm4" / "rig.toml"
HIL_WORN = RIGS / "hil_worn" / "rig.toml"
FACES_SCENE = Path(__file__).parent / "data" / "faces" / "scene.toml"


@pytest.fixture
def never_opened(monkeypatch) -> list:
    """The rig builders replaced by spies that fail the test if called."""
    import picker.rigs.hil
    import picker.rigs.real
    import picker.rigs.sim

    calls: list = []

    def never(*a, **k):
        calls.append(a)
        raise AssertionError("a rig was opened")

    for mod, name in [(picker.rigs.sim, "make_rig"), (picker.rigs.hil, "make_hil_rig"),
                      (picker.rigs.real, "make_real_rig")]:  # fmt: skip
        monkeypatch.setattr(mod, name, never)
    return calls


def _folder(tmp_path: Path) -> Path:
    """A rig folder of its own: copies of arm4's servo map and URDF, the simulated camera's
    intrinsics and the default scene, named by paths relative to the rig file."""
    rig = tmp_path / "rigs" / "mine"
    rig.mkdir(parents=True)
    for src in [
        data_path("hardware", "arm4.toml"),
        data_path("hardware", "arm4.urdf"),
        data_path("calibration", "sim_camera.yaml"),
        data_path("sim", "default.toml"),
    ]:
        shutil.copy(src, rig / src.name)
    return rig


_BASE = """backend = "{backend}"
[arm]
servo_map = "arm4.toml"
urdf = "arm4.urdf"
baud = 1000000
{arm}
[camera]
size = [640, 480]
intrinsics = "sim_camera.yaml"
{camera}
[task]
scene = "default.toml"
{detector}{task}
"""


def _rig(tmp_path: Path, backend: str = "sim", **parts: str) -> Path:
    rig = _folder(tmp_path)
    fill = {k: parts.get(k, "") for k in ("arm", "camera", "task")}
    text = _BASE.format(
        backend=backend, detector=parts.get("detector", 'detector = "truth"\n'), **fill
    )
    (rig / "rig.toml").write_text(text + parts.get("extra", ""))
    return rig / "rig.toml"


def _refused(argv: list[str], capsys) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    return err


class TestSmoke:
    def test_the_example_rig_files_load_and_check(self) -> None:
        sim = check_rig(load_rig_spec(SIM_ARM4))
        assert sim.spec.backend == "sim" and sim.truth is None
        assert sim.servo_map.name == "arm4" and sim.spec.detector.endswith("models/blocks")
        assert (sim.camera_model.width, sim.camera_model.height) == (640, 480)
        hil = check_rig(load_rig_spec(HIL_WORN))
        assert hil.spec.backend == "hil"
        assert Path(hil.truth.path) == data_path("sim", "truths", "worn_arm.toml")
        assert hil.truth.servos[0].offset_ticks == 37  # the worn arm's waist horn

    def test_open_rig_builds_the_hil_worn_arm_to_its_truth(self) -> None:
        """The HIL example through open_rig: the driver reads the worn horns' offsets
        (waist 37 ticks), the controller keeps the nominal camera."""
        from picker.camera import sim_camera
        from picker.rigs.hil import HilRig
        from picker.rigs.open import open_rig

        with open_rig(load_rig_spec(HIL_WORN), seed=1) as rig:
            assert isinstance(rig, HilRig) and rig.truth is not None
            ticks = rig.arm.present_ticks()
            waist = rig.servo_map.joints[0]
            assert ticks[waist.id] - waist.rad_to_ticks(rig.joints.joint_angles()[0]) == 37
            assert rig.camera_model.K.tolist() == sim_camera().K.tolist()
            assert rig.camera.model.fx == pytest.approx(sim_camera().fx * 1.025)

    def test_run_rig_places_a_block_from_another_folder(self, tmp_path, monkeypatch, capsys):
        """From a folder where none of the rig's relative paths exist: they are the rig
        file's. ``--detector truth`` overrides the file's (the shipped model) for speed."""
        monkeypatch.chdir(tmp_path)
        report = tmp_path / "r.json"
        argv = ["run", "--rig", str(SIM_ARM4), "--count", "1", "--detector", "truth",
                "--report", str(report), "--json", "--quiet", "--seed", "1"]  # fmt: skip
        code = main(argv)
        out = json.loads(capsys.readouterr().out)
        assert code == 0 and out["placed"] == 1, out
        run = json.loads(report.read_text())["run"]
        assert run["backend"] == "sim" and run["arm"] == "arm4" and run["truth"] is None
        assert Path(run["scene"]) == data_path("sim", "default.toml")

    def test_a_shipped_rig_is_found_by_its_name_from_any_folder(self, tmp_path, monkeypatch):
        monkeypatch.chdir(tmp_path)
        spec = load_rig_spec("rigs/hil_worn/rig.toml")
        assert spec.path == HIL_WORN and spec.servo_map == data_path("hardware", "arm4.toml")


class TestRefusedBeforeTheRigOpens:
    @pytest.mark.parametrize(
        "parts, key, words",
        [
            ({"arm": 'port = "/dev/x"'}, "arm.port", "only for real, not sim"),
            ({"camera": "sise = 3"}, "camera.sise", "unknown key (did you mean 'size'?)"),
            ({"extra": "[sim]\ntruth = 'gone.toml'\n"}, "sim.truth", "'gone.toml': no such file"),
            ({"extra": "[sim]\ntruth = 3\n"}, "sim.truth", "expected a non-empty string, got 3"),
        ],
    )
    def test_a_bad_rig_file_is_refused_naming_file_and_key(
        self, tmp_path, parts, key, words, never_opened, capsys
    ) -> None:
        rig = _rig(tmp_path, **parts)
        err = _refused(["run", "--rig", str(rig)], capsys)
        assert f"error: {rig}: {key}: " in err and words in err, err
        assert not never_opened

    @pytest.mark.parametrize(
        "edit, key, words",
        [
            (lambda r: (r / "arm4.toml").unlink(), "arm.servo_map", "'arm4.toml': no such file"),
            (
                lambda r: _sub(r, "baud = 1000000", 'baud = "fast"'),
                "arm.baud",
                "expected an integer",
            ),
            (lambda r: _sub(r, "baud = 1000000", "baud = 57600"), "arm.baud", "57600, but"),
            (
                lambda r: _sub(r, "size = [640, 480]", "size = [1280, 720]"),
                "camera.size",
                "1280x720, but",
            ),
            (
                lambda r: _sub(r, 'backend = "sim"', 'backend = "robot"'),
                "backend",
                "expected one of ['sim', 'hil', 'real']",
            ),
        ],
    )
    def test_a_mismatch_is_refused_naming_file_and_key(
        self, tmp_path, edit, key, words, never_opened, capsys
    ) -> None:
        rig = _rig(tmp_path)
        edit(rig.parent)
        err = _refused(["run", "--rig", str(rig)], capsys)
        assert f"error: {rig}: {key}: " in err and words in err, err
        assert not never_opened

    def test_an_arm_description_without_the_servo_maps_joints(
        self, tmp_path, never_opened, capsys
    ) -> None:
        rig = _rig(tmp_path)
        urdf = rig.parent / "arm4.urdf"
        urdf.write_text(urdf.read_text().replace('joint name="elbow"', 'joint name="knee"'))
        err = _refused(["run", "--rig", str(rig)], capsys)
        assert f"{rig}: arm.urdf: {urdf}: joints ['elbow'] not in the URDF" in err, err
        assert f"for the joints of {rig.parent / 'arm4.toml'}" in err
        assert not never_opened

    def test_intrinsics_of_another_image_size_than_the_simulated_camera(
        self, tmp_path, never_opened, capsys
    ) -> None:
        rig = _rig(tmp_path)
        _sub(rig.parent, "size = [640, 480]\n", "")
        cam = rig.parent / "sim_camera.yaml"
        cam.write_text(cam.read_text().replace("image_width: 640", "image_width: 800"))
        err = _refused(["run", "--rig", str(rig)], capsys)
        assert f"{rig}: camera.intrinsics: " in err, err
        assert "is for 800x480 images; the simulated camera renders 640x480" in err
        assert not never_opened

    def test_a_mount_older_than_the_servo_map_is_stale(
        self, tmp_path, never_opened, capsys
    ) -> None:
        rig = _rig(tmp_path, camera='mount = "camera_mount.yaml"')
        mount = rig.parent / "camera_mount.yaml"
        mount.write_text("parent: wrist_link\nframe: camera\ntranslation_m: [0.05, 0.0, 0.035]\n"
                         "rotation_thetau_rad: [-1.2092, 1.2092, -1.2092]\n")  # fmt: skip
        servo_map = rig.parent / "arm4.toml"
        t = servo_map.stat().st_mtime
        os.utime(mount, (t - 3600, t - 3600))  # solved an hour before the joints were
        err = _refused(["run", "--rig", str(rig)], capsys)
        assert f"{rig}: camera.mount: " in err and "is stale: the servo map" in err, err
        os.utime(mount, (t, t))  # as new as the servo map: fine
        assert check_rig(load_rig_spec(rig)).model is not None
        assert not never_opened

    def test_bins_the_detector_cannot_name(
        self, tmp_path, never_opened, capsys, monkeypatch
    ) -> None:
        """A scene of photo blocks with a model of the shipped classes (a stand-in: loading
        the weights takes seconds): refused naming task.detector."""
        from types import SimpleNamespace

        from picker.task import launch

        shipped = SimpleNamespace(classes=("cat", "turtle", "bird", "fish"))
        monkeypatch.setattr(launch, "load_detector", lambda spec, rig=None: shipped)
        models = os.path.relpath(data_path("models", "blocks"), tmp_path / "rigs" / "mine")
        scene = os.path.relpath(FACES_SCENE, tmp_path / "rigs" / "mine")
        rig = _rig(tmp_path, detector=f'detector = "{models}"\n')
        _sub(rig.parent, 'scene = "default.toml"', f'scene = "{scene}"')
        err = _refused(["run", "--rig", str(rig)], capsys)
        assert f"{rig}: task.detector: " in err and "does not know astronaut" in err, err
        assert not never_opened

    def test_a_servo_map_the_bus_does_not_answer_is_named_before_torque_on(
        self, tmp_path, capsys, monkeypatch
    ) -> None:
        """A real rig on the emulated bus (a pty) whose servos are arm4's, with a servo map
        that puts the waist on ID 9: refused naming the rig file, no torque came on."""
        from types import SimpleNamespace

        from picker.task import launch

        monkeypatch.setattr(
            launch, "load_detector", lambda spec, rig=None: SimpleNamespace(classes=())
        )
        emu = ServoBusEmulator(load_servo_map(data_path("hardware", "arm4.toml"))).start()
        try:
            emu.step(0.0)
            frames = tmp_path / "frames"
            frames.mkdir()
            from picker.rigs.sim import make_rig

            cv2.imwrite(str(frames / "f0000.png"), make_rig(None, 1).camera.read().image)
            rig = _rig(tmp_path, "real", arm=f'port = "{emu.port}"',
                       camera=f'device = "{frames}"', detector="")  # fmt: skip
            servo_map = rig.parent / "arm4.toml"
            text = servo_map.read_text()
            assert 'name = "waist"\nid = 1\n' in text
            servo_map.write_text(
                text.replace('name = "waist"\nid = 1\n', 'name = "waist"\nid = 9\n')
            )
            err = _refused(["run", "--rig", str(rig)], capsys)
            assert f"{rig}: arm.servo_map {rig.parent / 'arm4.toml'}: " in err, err
            assert "not answering: 9 (waist)" in err, err
            assert all(s.register_value("torque_enable") == 0 for s in emu.servos.values())
        finally:
            emu.stop()


class TestEdges:
    def test_flags_override_the_files_entries(self, tmp_path) -> None:
        scene = tmp_path / "s.toml"
        shutil.copy(data_path("sim", "default.toml"), scene)
        args = Namespace(rig=str(HIL_WORN), sim=True, scene=str(scene), truth="random")
        spec = rig_spec(args)
        assert spec.backend == "sim" and spec.scene == scene and spec.truth == "random"
        assert spec.servo_map == data_path("hardware", "arm4.toml")  # the file's
        assert {"backend", "scene", "truth"} <= spec.from_flags
        assert rig_spec(Namespace(rig=str(HIL_WORN), arm="arm5")).servo_map.name == "arm5.toml"

    def test_a_flag_that_does_not_fit_the_rigs_backend_names_the_flag(self, capsys) -> None:
        err = _refused(["run", "--rig", str(SIM_ARM4), "--camera", "0"], capsys)
        assert "error: --camera: only for real, not sim" in err, err

    def test_a_missing_rig_file(self, tmp_path, capsys) -> None:
        err = _refused(["run", "--rig", str(tmp_path / "rig.toml")], capsys)
        assert f"{tmp_path / 'rig.toml'}: rig file not found" in err

    def test_the_real_arm_needs_intrinsics_and_no_truth_detector(self, tmp_path) -> None:
        rig = _rig(tmp_path, "real")
        _sub(rig.parent, 'intrinsics = "sim_camera.yaml"\n', "")
        with pytest.raises(ConfigError, match="camera.intrinsics: the real arm needs"):
            load_rig_spec(rig)
        rig = _rig(tmp_path / "b", "real")
        with pytest.raises(ConfigError, match="task.detector: 'truth' needs a simulated"):
            load_rig_spec(rig)


def _sub(folder: Path, old: str, new: str) -> None:
    p = folder / "rig.toml"
    text = p.read_text()
    assert old in text, (old, text)
    p.write_text(text.replace(old, new, 1))


class TestArmTools:
    """``hw status|jog|torque`` and ``calibrate joints`` take the servo map and port from
    ``--rig`` (the emulated bus on a pty stands in for the arm)."""

    LATENCY = ["--latency-ms", "100"]

    def test_hw_status_reads_the_rigs_port_and_servo_map(self, tmp_path, capsys) -> None:
        with ServoBusEmulator(load_servo_map(data_path("hardware", "arm4.toml"))) as emu:
            rig = _rig(tmp_path, "real", arm=f'port = "{emu.port}"', detector="")
            assert main(["hw", "status", "--once", "--rig", str(rig), *self.LATENCY]) == 0
        rows = capsys.readouterr().out.splitlines()[2:]
        assert [r.split()[1] for r in rows] == ["waist", "shoulder", "elbow", "wrist_pitch",
                                                "gripper"]  # fmt: skip

    def test_calibrate_joints_writes_the_rigs_servo_map(self, tmp_path, monkeypatch, capsys):
        with ServoBusEmulator(load_servo_map(data_path("hardware", "arm4.toml"))) as emu:
            rig = _rig(tmp_path, "real", arm=f'port = "{emu.port}"', detector="")
            poses = iter([2000, 1000, 3000])

            def enter(prompt: str) -> str:
                emu.servos[1].write("present_position", next(poses))
                return ""

            monkeypatch.setattr("builtins.input", enter)
            argv = ["calibrate", "joints", "--joint", "waist", "--rig", str(rig), *self.LATENCY]
            assert main(argv) == 0
        assert load_servo_map(rig.parent / "arm4.toml").joints[0].zero_offset_ticks == 2000
        assert (rig.parent / "arm4.toml.bak").is_file()

    def test_a_rig_at_another_baud_is_refused_before_the_port_opens(self, tmp_path, capsys):
        with ServoBusEmulator(load_servo_map(data_path("hardware", "arm4.toml"))) as emu:
            rig = _rig(tmp_path, "real", arm=f'port = "{emu.port}"', detector="")
            _sub(rig.parent, "baud = 1000000", "baud = 57600")
            err = _refused(["hw", "torque", "on", "--rig", str(rig), *self.LATENCY], capsys)
            assert emu.stats["packets_in"] == 0
        assert f"{rig}: arm.baud: 57600, but {rig.parent / 'arm4.toml'} sets waist" in err, err

    def test_the_camera_tools_take_the_rigs_camera_and_intrinsics(self, tmp_path, capsys):
        """No webcam here: device 37 never opens; that the error names it shows the device
        came from the rig file (and, for hand-eye, that its intrinsics passed for
        --calibration)."""
        rig = _rig(tmp_path, "real", camera="device = 37", detector="")
        err = _refused(["calibrate", "camera", "--live", "--rig", str(rig), "--quiet"], capsys)
        assert "camera device 37" in err, err
        argv = ["calibrate", "hand-eye", "--live", "--rig", str(rig), "--quiet"]
        err = _refused([*argv, "--port", "/dev/ttyNOPE"], capsys)
        assert "--live needs --calibration" not in err
        assert "camera device 37 does not open" in err, err


class TestSimRender:
    def test_sim_render_of_a_rig_file(self, tmp_path, capsys) -> None:
        """``sim render --rig``: the nominal sim rig renders the frame ``sim render`` does;
        the worn HIL rig renders through its true lens and mount, unlike ``--hil``."""
        names = ("plain", "nominal", "hil", "worn")
        plain, nominal, hil, worn = (tmp_path / f"{n}.png" for n in names)
        for argv, out in [([], plain), (["--rig", str(SIM_ARM4)], nominal), (["--hil"], hil),
                          (["--rig", str(HIL_WORN)], worn)]:  # fmt: skip
            assert main(["sim", "render", *argv, "--seed", "1", "--out", str(out)]) == 0
        assert "HIL: driver on" in capsys.readouterr().out
        a, b, h, w = (cv2.imread(str(p)).astype(int) for p in (plain, nominal, hil, worn))
        assert (a == b).all()
        assert abs(h - w).mean() > 5 * abs(a - h).mean()  # the truth moved the view
