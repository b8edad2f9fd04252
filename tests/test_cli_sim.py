"""The command line: sim render (PNG, overlay, truth JSON, rerun recording) and bench render."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from picker.cli import main

RERUN = Path(sys.executable).with_name("rerun")


def test_help_lists_commands(capsys) -> None:
    try:
        main(["--help"])
    except SystemExit as e:
        assert e.code == 0
    out = capsys.readouterr().out
    assert "sim" in out and "bench" in out


def test_render_writes_png_and_truth(tmp_path: Path, capsys) -> None:
    out = tmp_path / "frame.png"
    truth = tmp_path / "truth.json"
    assert main(["sim", "render", "--seed", "1", "--out", str(out), "--truth", str(truth)]) == 0
    img = cv2.imread(str(out))
    assert img.shape == (480, 640, 3)
    t = json.loads(truth.read_text())
    assert len(t["blocks"]) >= 3
    assert f"wrote {out}" in capsys.readouterr().out
    overlay = tmp_path / "overlay.png"
    assert main(["sim", "render", "--seed", "1", "--out", str(overlay), "--overlay"]) == 0
    diff = np.abs(cv2.imread(str(overlay)).astype(int) - img.astype(int)).sum(axis=2) > 0
    assert 100 < diff.sum() < 0.2 * diff.size  # boxes and markers drawn, frame otherwise equal


def test_render_rerun_recording(tmp_path: Path) -> None:
    rrd = tmp_path / "run.rrd"
    assert (
        main(
            [
                "sim",
                "render",
                "--seed",
                "2",
                "--out",
                str(tmp_path / "f.png"),
                "--rerun-save",
                str(rrd),
            ]
        )
        == 0
    )
    assert rrd.read_bytes()[:4] == b"RRF2"
    env = {**os.environ, "RERUN_ANALYTICS": "false"}
    res = subprocess.run(
        [str(RERUN), "rrd", "print", str(rrd)], capture_output=True, text=True, env=env, timeout=60
    )
    assert res.returncode == 0, res.stderr
    for entity in ("world/camera/image", "world/blocks", "world/arm/elbow", "world/arm/tool"):
        assert entity in res.stdout


def test_bad_scene_is_one_line_error(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[blocks]\nside = 'big'\n")
    assert main(["sim", "render", "--scene", str(bad), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "blocks.side" in err and "Traceback" not in err


def test_bench_render_json(capsys) -> None:
    assert main(["bench", "render", "--frames", "3"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["frames"] == 3 and r["image_size"] == [640, 480]
    assert 0 < r["render_ms_median"] <= r["render_ms_p95"]


def test_console_script_runs() -> None:
    exe = Path(sys.executable).with_name("picker")
    res = subprocess.run(
        [str(exe), "sim", "render", "--help"], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0 and "--overlay" in res.stdout
