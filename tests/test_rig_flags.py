"""``--rig FILE`` on ``picker servo align`` and ``picker servo teach``: the rig file's paths
are the ones used (a bad one is named, exit 2, before anything runs; a good one's arm is
the one taught on), and a rig that is not simulated is refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from picker.cli import main
from picker.paths import data_path


def _rig(folder: Path, *, servo_map: str = "arm4.toml", backend: str = "sim") -> Path:
    """A sim rig file in ``folder`` naming ``hardware/<servo_map>`` (absolute paths)."""
    folder.mkdir(parents=True, exist_ok=True)
    hw = data_path("hardware")
    text = (
        f'backend = "{backend}"\n\n[arm]\nservo_map = "{hw / servo_map}"\n\n'
        f'[task]\nscene = "{data_path("sim", "default.toml")}"\n'
    )
    if backend == "real":
        text += f'\n[camera]\nintrinsics = "{data_path("calibration", "sim_camera.yaml")}"\n'
    path = folder / "rig.toml"
    path.write_text(text)
    return path


def _refused(argv: list[str], capsys) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize("command", ["align", "teach"])
def test_a_bad_servo_map_in_the_rig_file_is_named(command, tmp_path, capsys) -> None:
    rig = _rig(tmp_path, servo_map="nope.toml")
    out = tmp_path / ("a.png" if command == "align" else "s.json")
    err = _refused(["servo", command, "--rig", str(rig), "--out", str(out)], capsys)
    assert f"{rig}: arm.servo_map: " in err and "nope.toml" in err and "no such file" in err, err
    assert not out.exists()


@pytest.mark.parametrize("command", ["align", "teach"])
def test_a_real_rig_file_is_refused_without_sim(command, tmp_path, capsys) -> None:
    rig = _rig(tmp_path, backend="real")
    err = _refused(["servo", command, "--rig", str(rig)], capsys)
    assert f"{rig} is a real rig (add --sim" in err, err


def test_neither_sim_nor_rig_says_both(capsys) -> None:
    err = _refused(["servo", "teach"], capsys)
    assert "use --sim or --rig FILE" in err, err


def test_align_refuses_miscalibrate_beside_a_rig_file(tmp_path, capsys) -> None:
    rig = _rig(tmp_path)
    err = _refused(["servo", "align", "--rig", str(rig), "--miscalibrate", "0.1"], capsys)
    assert "a rig file has its own (sim.truth): give one" in err, err


def test_teach_uses_the_rig_files_arm(tmp_path, capsys) -> None:
    """The rig file names arm5: s* is taught on arm5 (without --rig the default is arm4)."""
    rig = _rig(tmp_path, servo_map="arm5.toml")
    out = tmp_path / "s.json"
    assert main(["servo", "teach", "--rig", str(rig), "--out", str(out)]) == 0, capsys.readouterr()
    assert json.loads(out.read_text())["arm"] == "arm5"


def test_nothing_builds_rigs_but_open_rig() -> None:
    """Outside picker/rigs/ rigs are built by ``open_rig`` (``open_sim_rig``), from a rig
    spec or from ``rig_parts`` changed by the caller; a direct call of ``make_rig``,
    ``make_hil_rig`` or ``make_real_rig`` in any other module fails here (docstring
    examples aside)."""
    import re

    root = Path(__file__).resolve().parents[1]
    call = re.compile(r"\bmake_(rig|hil_rig|real_rig)\(")
    assert call.search("rig = make_hil_rig(scene, seed)") and not call.search("remake_rig(")
    found: dict[str, list[int]] = {}
    for path in sorted((root / "picker").rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        if rel.startswith("picker/rigs/"):
            continue
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            text = line.strip()
            if call.search(text) and not text.startswith((">>>", "...", "def ")):
                found.setdefault(rel, []).append(n)
    assert not found, found
