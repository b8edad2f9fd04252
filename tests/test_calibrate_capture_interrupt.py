"""Ctrl-C during a live capture keeps every frame kept so far in --save-images (each is
written as it is kept), and Ctrl-C while the command is still starting (imports, parser)
is a clean exit 130, not a KeyboardInterrupt traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import pytest
from _calib_helpers import rendered_set

from picker.cli import _calibration_sources as sources
from picker.cli import main

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def recorded(tmp_path: Path) -> Path:
    """A recorded session: the rendered set as consecutive frames of an image folder."""
    folder = tmp_path / "session"
    folder.mkdir()
    for i, v in enumerate(rendered_set("chessboard").views[:8]):
        cv2.imwrite(str(folder / f"frame{i:03d}.png"), v.image)
    return folder


def test_ctrl_c_mid_capture_keeps_the_kept_frames(
    recorded: Path, tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    kept: list[str] = []

    def log(msg: str) -> None:  # the progress line after a keep; Ctrl-C after the third
        if msg.startswith("kept"):
            kept.append(msg)
            if len(kept) == 3:
                raise KeyboardInterrupt

    monkeypatch.setattr(sources, "stderr", log)
    saved = tmp_path / "saved"
    argv = ["calibrate", "camera", "--live", "--device", str(recorded), "--views", "20"]
    argv += ["--size", "9x6", "--square", "0.018", "--save-images", str(saved)]
    assert main(argv) == 130
    files = sorted(p.name for p in saved.iterdir())
    assert len(files) == 3 and all(f.startswith("live") and f.endswith(".png") for f in files)
    for f in files:
        assert cv2.imread(str(saved / f)).shape == (480, 640, 3)


def test_ctrl_c_while_starting_is_a_clean_130() -> None:
    """SIGINT lands while the command modules are imported (in build_parser)."""
    code = (
        "import os, signal, sys\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "import picker.cli as cli\n"
        "real = cli.build_parser\n"
        "def interrupted():\n"
        "    os.kill(os.getpid(), signal.SIGINT)\n"
        "    return real()\n"
        "cli.build_parser = interrupted\n"
        "sys.exit(cli.main(['calibrate', 'camera', '--help']))\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 130, r.stderr
    assert "Traceback" not in r.stderr and r.stderr.strip() == "picker: interrupted"
