"""Hostile options and output destinations: a usage error (exit code 2) naming the option,
before any work starts, and no file damaged (issue 11)."""

from __future__ import annotations

from pathlib import Path

import pytest

from picker.cli import main


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Exit code and stderr of ``picker ARGV`` run in this process."""
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's usage errors
        code = int(e.code or 0)
    return code, capsys.readouterr().err


# (argv, fragments the message must hold): each must fail at the option, before any work.
OPTIONS: list[tuple[list[str], tuple[str, ...]]] = [
    (["sim", "render", "--seed", "-1"], ("--seed", "'-1'")),
    (["servo", "align", "--sim", "--seed", "-1"], ("--seed", "'-1'")),
    (["servo", "teach", "--sim", "--seed", "x"], ("--seed", "'x'")),
    (["servo", "align", "--sim", "--noise", "nan"], ("--noise", "finite", "'nan'")),
    (["servo", "align", "--sim", "--noise", "-1"], ("--noise", "'-1'")),
    (["servo", "align", "--sim", "--start-jitter", "inf"], ("--start-jitter", "'inf'")),
    (["bench", "loop", "--trials", "0"], ("--trials", "positive", "'0'")),
    (["bench", "align", "--trials", "0"], ("--trials", "positive", "'0'")),
    (["bench", "render", "--frames", "-3"], ("--frames", "'-3'")),
    (["bench", "fiducials", "--frames", "0"], ("--frames", "'0'")),
    (["bench", "pick", "--trials", "0"], ("--trials", "'0'")),
    (["run", "--count", "0"], ("--count", "'0'")),
    (["run", "--seed", "1e3"], ("--seed", "'1e3'")),
    (["calibrate", "camera", "--sim", "--seed", "-1"], ("--seed", "'-1'")),
    (["calibrate", "camera", "--sim", "--square", "0"], ("--square", "'0'")),
    (["calibrate", "camera", "--sim", "--min-views", "0"], ("--min-views", "'0'")),
    (["calibrate", "hand-eye", "--sim", "--views", "-1"], ("--views", "'-1'")),
    (["calibrate", "joints", "--margin-deg", "-5"], ("--margin-deg", "'-5'")),
    (["calibrate", "joints", "--margin-deg", "nan"], ("--margin-deg", "'nan'")),
    (["camera", "list", "--max-index", "-1"], ("--max-index", "'-1'")),
    (["camera", "check", "--seconds", "nan"], ("--seconds", "'nan'")),
]


@pytest.mark.parametrize(("argv", "fragments"), OPTIONS, ids=[" ".join(a) for a, _ in OPTIONS])
def test_bad_option_is_a_usage_error(
    capsys: pytest.CaptureFixture[str], argv: list[str], fragments: tuple[str, ...]
) -> None:
    code, err = run_cli(argv, capsys)
    assert code == 2
    assert "Traceback" not in err
    assert all(f in err for f in fragments), err


def _outputs(tmp: Path) -> list[tuple[list[str], tuple[str, ...]]]:
    file = tmp / "file"
    return [
        (["sim", "render", "--out", str(file / "f.png")], ("--out", f"{file} is a file")),
        (["sim", "render", "--out", str(tmp / "f.jpg")], ("--out", "expected a .png")),
        (["sim", "render", "--out", str(tmp)], ("--out", "expected a .png")),
        (["sim", "render", "--out", str(tmp / "d.png")], ("--out", "is a folder")),
        (
            ["sim", "render", "--out", str(tmp / "ok.png"), "--truth", str(file / "t.json")],
            ("--truth", "is a file"),
        ),
        (["sim", "render", "--out", "/proc/f.png"], ("--out", "cannot write in /proc")),
        (["servo", "align", "--sim", "--out", str(tmp / "a.txt")], ("--out", "expected a .png")),
        (["servo", "align", "--sim", "--out", str(file / "a.png")], ("--out", "is a file")),
        (
            ["servo", "align", "--sim", "--rerun-save", str(tmp / "a.png")],
            ("--rerun-save", ".rrd"),
        ),
        (["servo", "teach", "--sim", "--out", str(file / "s.json")], ("--out", "is a file")),
        (["run", "--graph", str(tmp / "g.txt")], ("--graph", ".dot or .mmd")),
        (["run", "--figures", str(file)], ("--figures", "is a file")),
        (["run", "--rerun-save", str(file / "r.rrd")], ("--rerun-save", "is a file")),
        (
            ["calibrate", "camera", "--sim", "--views", "8", "--out", str(file / "c.yaml")],
            ("--out", "is a file"),
        ),
        (
            ["calibrate", "camera", "--sim", "--views", "8", "--out", str(tmp / "c.txt")],
            ("--out", ".yaml or .yml"),
        ),
        (
            ["calibrate", "hand-eye", "--sim", "--views", "4", "--out", str(file / "m.yaml")],
            ("--out", "is a file"),
        ),
        (
            ["calibrate", "check", "--calibration", str(tmp / "c.yaml"), "--images", str(tmp)]
            + ["--out", str(file)],
            ("--out", "is a file, not a folder"),
        ),
    ]


@pytest.mark.parametrize("case", range(17))
def test_bad_output_fails_before_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: int
) -> None:
    (tmp_path / "file").write_bytes(b"keep me")
    (tmp_path / "d.png").mkdir()
    cases = _outputs(tmp_path)
    assert len(cases) == 17
    argv, fragments = cases[case]
    code, err = run_cli(argv, capsys)
    assert code == 2, err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert all(f in err for f in fragments), err
    assert (tmp_path / "file").read_bytes() == b"keep me"
    # Checked before the work: nothing was rendered or written beside it.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.png", "file"]


def test_missing_input_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, err = run_cli(["servo", "align", "--sim", "--desired", str(tmp_path / "no.json")], capsys)
    assert code == 2 and "Traceback" not in err
    assert f"{tmp_path / 'no.json'}: file not found" in err


def test_os_error_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """An OS error from inside a command (a lost device, a full disk) is not a traceback."""
    import picker.cli.servo as servo_cli

    def lost(args: object) -> int:
        raise OSError(5, "Input/output error", "/dev/ttyUSB0")

    monkeypatch.setattr(servo_cli, "cmd_sim", lost)
    code, err = run_cli(["servo", "sim", "--scenario", "scenarios/square.toml"], capsys)
    assert code == 2
    assert err == "picker: error: /dev/ttyUSB0: Input/output error\n"


def test_failed_write_leaves_the_old_file_and_no_debris(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A full disk at the moment of replacing: an OutputError, the old file intact."""
    import os

    from picker.errors import OutputError
    from picker.fileio import atomic_write_text

    path = tmp_path / "map.toml"
    path.write_text("old")

    def full(src: object, dst: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(OutputError, match=r"cannot write .*map.toml: No space left on device"):
        atomic_write_text(path, "new", backup=True)
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.toml", "map.toml.bak"]
