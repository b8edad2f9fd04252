"""SIGTERM (``systemctl stop``, ``docker stop``, ``timeout``) stops the arm as Ctrl-C does:
exit 143, the report printed, the rerun recording finished (its footer written); and a run
that fails before it starts leaves an existing recording as it was."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from picker.cli import main
from picker.paths import default_scene_path
from picker.task.launch import check_resume
from picker.task.resume import RunContext

#: The last bytes of a finished .rrd file (rerun writes its footer on disconnect).
RRD_FOOTER = b"RRF2FOOT"


def _spawn(args: list[str]) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1", RERUN_ANALYTICS="false")
    return subprocess.Popen(
        [sys.executable, "-m", "picker", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        # a launcher without job control leaves SIGINT ignored in its children
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip


def test_sigterm_stops_safely_with_exit_143(tmp_path: Path) -> None:
    """SIGTERM while the HIL arm servos on a block (real time: it lands mid-alignment)."""
    rrd, report = tmp_path / "run.rrd", tmp_path / "report.json"
    p = _spawn(
        ["run", "--hil", "--seed", "1", "--detector", "truth", "--count", "1",
         "--rerun-save", str(rrd), "--log-json", "--report", str(report)]
    )  # fmt: skip
    assert p.stderr is not None
    seen = []
    for line in p.stderr:  # wait until it is moving a block
        seen.append(line)
        if '"to": "ALIGN"' in line:
            break
    first = json.loads(next(s for s in seen if s.startswith("{")))
    assert first["from"] == "INIT" and 0 <= first["t"] < 5  # from the run's start, on HIL too
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=60)
    err = "".join(seen) + err
    assert p.returncode == 143, err[-2000:]
    assert "final state FAULT: terminated (SIGTERM): arm stopped" in out, out
    assert "Traceback" not in err
    data = rrd.read_bytes()
    assert data[:4] == b"RRF2" and RRD_FOOTER in data[-16:]
    assert not list(tmp_path.glob(".*partial"))
    # the report on disk is one --resume reads, for this run's context
    earlier = check_resume(report, RunContext.of("hil", default_scene_path(), 1, "arm4"))
    assert earlier.state == "FAULT" and earlier.world is not None


def test_a_run_that_fails_before_it_starts_leaves_the_recording(tmp_path: Path, capsys) -> None:
    rrd = tmp_path / "old.rrd"
    rrd.write_bytes(b"RRF2 an earlier run's recording" * 1000)
    before = rrd.read_bytes()
    for bad in (["--detector", "nonexistent"], ["--arm", "arm9"]):
        code = main(["run", "--sim", "--seed", "1", "--rerun-save", str(rrd), *bad])
        assert code == 2, capsys.readouterr().err
        assert rrd.read_bytes() == before, bad
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.rrd"]
