"""Hostile configuration files, through the command that reads each: exit code 2, no
traceback, and a message that names the file, the key and the value (issue 11).

Each case edits one shipped file (``old`` -> ``new``) and runs the command in process.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from picker.camera import load_camera
from picker.cli import main
from picker.paths import data_path

SCENE = data_path("sim", "default.toml")
FIDUCIALS = data_path("calibration", "fiducials.toml")
SCENARIO = data_path("sim", "scenarios", "square.toml")
CAMERA = data_path("calibration", "sim_camera.yaml")

_SCENE_TEXT = SCENE.read_text()
_BINS = _SCENE_TEXT[_SCENE_TEXT.index("[[bin]]") : _SCENE_TEXT.index("[lighting]")]
_ONE_BIN_TABLE = '[bin]\nlabel = "cat"\ncenter = [0.06, 0.2]\ncolor = [40, 110, 200]\n\n'


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Exit code and stderr of ``picker ARGV`` run in this process."""
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's usage errors
        code = int(e.code or 0)
    return code, capsys.readouterr().err


def _command(kind: str, path: Path, tmp: Path) -> list[str]:
    return {
        "scene": ["sim", "render", "--scene", str(path), "--out", str(tmp / "f.png")],
        "fiducials": ["bench", "fiducials", "--frames", "1", "--config", str(path)],
        "scenario": ["servo", "sim", "--scenario", str(path)],
        "camera": ["camera", "check", "--calibration", str(path), "--device", "99"],
        "detector": ["detector", "dataset", "--scene", str(path), "--out", str(tmp / "d")]
        + ["--n", "1"],
    }[kind]


_BASE = {
    "scene": SCENE,
    "fiducials": FIDUCIALS,
    "scenario": SCENARIO,
    "camera": CAMERA,
    "detector": SCENE,  # its [detector] table
}

# (kind, old, new, key named, fragment of the message that shows the value or the fix)
CASES: list[tuple[str, str, str, str, str]] = [
    # scene: the cases
    ("scene", "size = [0.7, 0.7]", "size = [-0.7, -0.7]", "table.size", "got -0.7"),
    ("scene", "size = [0.7, 0.7]", "size = [0, 0]", "table.size", "got 0"),
    ("scene", "count = [3, 5]", "count = [5, 3]", "blocks.count", "got [5, 3]"),
    ("scene", "region_x = [0.15, 0.25]", "region_x = [nan, 0.25]", "blocks.region_x", "nan"),
    ("scene", "yaw_deg = [-15.0, 15.0]", "yaw_deg = [-1e308, 1e308]", "blocks.yaw_deg", "1e+308"),
    ("scene", '[arm]\ndescription = "arm4"', 'arm = "arm4"', "arm", "got 'arm4'"),
    ("scene", _BINS, _ONE_BIN_TABLE, "bin", "[[bin]]"),
    ("scene", "intensity = [0.8, 1.15]", "intensity = [nan, nan]", "lighting.intensity", "nan"),
    ("scene", "color_jitter = 0.04", "color_jitter = -5", "lighting.color_jitter", "got -5"),
    ("scene", "min_gap = 0.012", "min_gap = -1", "blocks.min_gap", "got -1"),
    ("scene", "side = 0.03 ", "sidee = 0.03 ", "blocks.sidee", "did you mean 'side'"),
    ("scene", "[lighting]", "[lightning]", "lightning", "did you mean 'lighting'"),
    ("scene", "size = [0.08, 0.08]", "size = [-0.08, 0.08]", "bin[0].size", "got -0.08"),
    # scene: more of the same classes
    ("scene", "fiducial_side = 0.006", "fiducial_side = 0.02", "blocks", "do not fit"),
    ("scene", '"turtle"]', '"turtel"]', "blocks.classes", "did you mean 'turtle'"),
    ("scene", "count = [3, 5]", "count = 1000000", "blocks.count", "1000000"),
    ("scene", "side = 0.03 ", 'side = "big" ', "blocks.side", "got 'big'"),
    ("scene", "color = [222, 216, 205]", "color = [300, 0, 0]", "table.color", "got 300"),
    ("scene", "center = [0.06, 0.20]", "center = [inf, 0.20]", "bin[0].center", "inf"),
    ("scene", 'label = "cat"', 'label = "cow"', "bin[0].label", "'cow'"),
    ("scene", 'description = "arm4"', 'description = "arm9"', "arm.description", "arm9"),
    # fiducial config
    ("fiducials", "open_px = 3", "open_px = nan", "morphology.open_px", "nan"),
    ("fiducials", "open_px = 3", "open_px = inf", "morphology.open_px", "inf"),
    ("fiducials", "sat_min = 120", "sat_min = -1", "threshold.sat_min", "got -1"),
    ("fiducials", "area_px = [40, 8000]", "area_px = [nan, 8000]", "blob.area_px", "nan"),
    ("fiducials", "max_jump_px = 25", "max_jump_px = 1e400", "track.max_jump_px", "inf"),
    (
        "fiducials",
        "hue_low_max = 8",
        "hue_lo_max = 8",
        "threshold.hue_lo_max",
        "did you mean 'hue_low_max'",
    ),
    ("fiducials", "[track]", "[trak]", "trak", "did you mean 'track'"),
    # scenario
    ("scenario", "dt = 0.04", "dt = nan", "sim.dt", "nan"),
    ("scenario", "max_steps = 500", "max_steps = -1", "sim.max_steps", "got -1"),
    ("scenario", "max_linear = 0.1", "max_linear = inf", "sim.max_linear", "inf"),
    ("scenario", "[0.0, 683.23, 222.6395]", "[0.0, inf, 222.6395]", "camera.K", "finite"),
    ("scenario", "lambda0 = 4.0", "lambda0 = -4.0", "law.gain.lambda0", "got -4.0"),
    ("scenario", "slope0 = 30.0", "slope_0 = 30.0", "law.gain.slope_0", "did you mean 'slope0'"),
    ("scenario", "[stop]", "[stopp]", "stopp", "did you mean 'stop'"),
    ("scenario", 'depth = "true"', 'depth = "ture"', "law.depth", "did you mean 'true'"),
    # the scene's [detector] table (the detector's randomisation ranges)
    ("detector", "tilt_deg = 8.0 ", "tilt_deg = nan ", "detector.tilt_deg", "nan"),
    ("detector", "region_x = [0.11, 0.29]", "region_x = [0.11, inf]", "detector.region_x", "inf"),
    ("detector", "greyscale_p = 0.1", "greyscale_p = 2", "detector.greyscale_p", "got 2"),
    # camera YAML
    ("camera", "image_width: 640", "image_width: -640", "image_width", "-640"),
    (
        "camera",
        "image_height: 480",
        "image_height: 480\nimage_height: 240",
        "image_height",
        "duplicate",
    ),
    ("camera", "data: [ 683.23,", "data: [ .nan,", "camera_matrix", "finite"),
]


@pytest.mark.parametrize(
    ("kind", "old", "new", "key", "fragment"),
    CASES,
    ids=[f"{c[0]}:{c[3]}:{c[2][:30]}" for c in CASES],
)
def test_hostile_file_is_a_clear_error(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    kind: str,
    old: str,
    new: str,
    key: str,
    fragment: str,
) -> None:
    base = _BASE[kind]
    text = base.read_text()
    assert old in text, old
    path = tmp_path / f"hostile{base.suffix}"
    path.write_text(text.replace(old, new, 1))
    code, err = run_cli(_command(kind, path, tmp_path), capsys)
    assert code == 2, err
    assert "Traceback" not in err
    assert str(path) in err and key in err and fragment in err, err
    assert err.count("\n") == 1, err  # one line
    assert not (tmp_path / "f.png").exists() and not (tmp_path / "d").exists()


def test_shipped_files_load(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, err = run_cli(_command("scenario", SCENARIO, tmp_path), capsys)
    assert code == 0, err


def test_camera_exponent_without_dot_is_a_number(tmp_path: Path) -> None:
    # cv2.FileStorage reads 6.8323e2 and 683.23e0 alike; so must the loader (it read a string).
    text = CAMERA.read_text().replace("data: [ 683.23,", "data: [ 68323e-2,", 1)
    assert text != CAMERA.read_text()
    p = tmp_path / "cam.yaml"
    p.write_text(text)
    assert load_camera(p).fx == pytest.approx(683.23)


_MOUNT = """parent: wrist_link
frame: camera
translation_m: [0.01, 0.0, 0.05]
rotation_thetau_rad: [0.0, 0.0, 1.5]
views: 12
"""


@pytest.mark.parametrize(
    ("old", "new", "key", "fragment"),
    [
        ("[0.01, 0.0, 0.05]", "[.nan, 0.0, 0.05]", "translation_m", "nan"),
        ("[0.01, 0.0, 0.05]", "[0.01, 0.0]", "translation_m", "list of 3"),
        ("[0.0, 0.0, 1.5]", "[0.0, 0.0, 1e9]", "rotation_thetau_rad", "1000000000.0"),
        ("parent: wrist_link\n", "", "parent", "missing"),
        ("views: 12", "views: 12\nviews: 13", "views", "duplicate key"),
    ],
)
def test_hostile_mount_file(tmp_path: Path, old: str, new: str, key: str, fragment: str) -> None:
    from picker.calibration.mount import load_mount
    from picker.errors import ConfigError

    path = tmp_path / "mount.yaml"
    assert old in _MOUNT
    path.write_text(_MOUNT.replace(old, new, 1))
    with pytest.raises(ConfigError) as e:
        load_mount(path)
    assert str(path) in str(e.value) and key in str(e.value) and fragment in str(e.value)


def test_mount_file_exponent_is_a_number(tmp_path: Path) -> None:
    from picker.calibration.mount import load_mount

    path = tmp_path / "mount.yaml"
    path.write_text(_MOUNT.replace("0.01, 0.0, 0.05", "1e-2, 0.0, 5e-2"))
    m = load_mount(path)
    assert m.T_parent_frame[:3, 3].tolist() == pytest.approx([0.01, 0.0, 0.05])
    assert m.info == {"views": 12}


def test_debug_shows_the_traceback(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.toml"
    path.write_text(_SCENE_TEXT.replace("min_gap = 0.012", "min_gap = -1"))
    code, err = run_cli(["--debug", *_command("scene", path, tmp_path)], capsys)
    assert code == 2
    assert "Traceback" in err and "ConfigError" in err and "blocks.min_gap" in err
