"""``picker detector dataset --workers 2`` stopped by Ctrl-C or SIGTERM: it stops at once
(no worker tracebacks, no rendering on), exits 130 / 143, and leaves a readable partial
set: annotations.json lists exactly the image files left, each with its labels."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from picker.detection.data import load_dataset
from picker.paths import data_path

N = 400  # far more than a few seconds of rendering on two workers


def _start(out: Path) -> subprocess.Popen:
    cmd = ["detector", "dataset", "--scene", str(data_path("sim", "default.toml"))]
    cmd += ["--n", str(N), "--workers", "2", "--out", str(out)]
    return subprocess.Popen(
        [sys.executable, "-m", "picker", *cmd],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
        # a launcher without job control leaves SIGINT ignored in its children
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip


@pytest.mark.realtime
@pytest.mark.parametrize(
    "sig, group, rc",
    [
        (signal.SIGINT, True, 130),  # Ctrl-C: the terminal signals the whole group
        (signal.SIGTERM, False, 143),  # `timeout`, `kill PID`: the parent alone
        (signal.SIGTERM, True, 143),  # systemd's control-group kill: every process
    ],
    ids=["ctrl-c", "sigterm-parent", "sigterm-group"],
)
def test_a_stopped_render_ends_at_once_with_a_readable_partial_set(
    sig: signal.Signals, group: bool, rc: int, tmp_path: Path
) -> None:
    out = tmp_path / "data"
    p = _start(out)
    deadline = time.monotonic() + 60
    while len(list((out / "images").glob("*.jpg"))) < 4:  # the workers are rendering
        assert p.poll() is None and time.monotonic() < deadline, p.communicate()[1][-2000:]
        time.sleep(0.05)
    time.sleep(1.0)  # a file is written before its labels reach the parent: let some arrive
    t0 = time.monotonic()
    os.killpg(p.pid, sig) if group else p.send_signal(sig)
    _, err = p.communicate(timeout=30)
    stopped_in = time.monotonic() - t0
    assert p.returncode == rc, err[-2000:]
    assert "Traceback" not in err and "BrokenPipe" not in err, err[-2000:]
    assert stopped_in < 5.0, f"took {stopped_in:.1f} s to stop"
    data = load_dataset(out)  # readable, every box valid
    doc = json.loads((out / "annotations.json").read_text())
    assert doc["info"]["interrupted"] is True and doc["info"]["rendered"] == len(data)
    assert 0 < len(data) < N
    listed = {Path(im.path).name for im in data.images}
    assert listed == {f.name for f in (out / "images").iterdir()}  # no unlabelled files
    assert f"{len(data)} of {N} images kept" in err


@pytest.mark.realtime
def test_sigterm_during_training_exits_143_without_a_traceback(tmp_path: Path) -> None:
    """SIGTERM's default ended training with no word (exit -15); now it ends as Ctrl-C
    does: exit 143 and one line (checkpoints are written atomically, so --resume works)."""
    import cv2
    import numpy as np

    d = tmp_path / "set"
    (d / "images").mkdir(parents=True)
    cv2.imwrite(str(d / "images" / "x.png"), np.full((48, 64, 3), 90, np.uint8))
    doc = {
        "images": [{"id": 1, "file_name": "x.png", "width": 64, "height": 48}],
        "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [9, 9, 30, 30]}],
        "categories": [{"id": 1, "name": "cat"}],
    }
    (d / "annotations.json").write_text(json.dumps(doc))
    cmd = ["detector", "train", "--data", str(d), "--out", str(tmp_path / "m")]
    cmd += ["--epochs", "100000", "--batch-size", "1", "--val-fraction", "0"]
    cmd += ["--stages", "detector"]  # the recipe's detector stage alone (pre-training first)
    p = subprocess.Popen(
        [sys.executable, "-m", "picker", *cmd],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )  # fmt: skip
    assert p.stderr is not None
    lines: list[str] = []  # read on a thread: nothing is lost in a reader's buffer
    reader = threading.Thread(target=lambda: lines.extend(p.stderr), daemon=True)  # type: ignore[arg-type]
    reader.start()
    deadline = time.monotonic() + 120
    while not any(ln.startswith("train [") for ln in lines):  # the bar's first line
        assert p.poll() is None and time.monotonic() < deadline, "".join(lines)[-2000:]
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)
    p.wait(timeout=60)
    reader.join(timeout=10)
    err = "".join(lines)
    assert p.returncode == 143, err[-2000:]
    assert "Traceback" not in err and "picker: terminated (SIGTERM)" in err, err[-2000:]
