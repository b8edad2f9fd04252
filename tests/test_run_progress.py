"""What ``picker run`` shows while it works and after: readable progress lines by default
(JSON lines with ``--log-json``), the report in pick order with its time base, and option
mistakes and ``--graph`` answered without importing torch."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
from pathlib import Path

import pytest

from picker.task.progress import describe, show_progress
from picker.task.report import BlockReport, RunReport


def _tr(src, event, dst, reason="", block=None, t=1.25, dt=0.5):
    return {"t": t, "from": src, "event": event, "to": dst, "reason": reason,
            "block": block, "dt": dt}  # fmt: skip


def test_readable_lines_for_the_steps_a_person_follows() -> None:
    d = describe(_tr("DETECT", "more survey poses", "SURVEY", "5 blocks found in survey view 2"))
    assert d == "[    1.2 s] DETECT: 5 blocks found in survey view 2"
    d = describe(_tr("ALIGN", "ok", "GRASP", "RMS 0.342 px", "fish-1", dt=2.14))
    assert d == "[    1.2 s] ALIGN fish-1: RMS 0.342 px in 2.1 s"
    d = describe(_tr("RELEASE", "ok", "RETREAT", "fish-1 in fish bin", "fish-1"))
    assert d == "[    1.2 s] RELEASE fish-1: in fish bin"
    d = describe(_tr("ALIGN", "fault", "FAULT", "terminated (SIGTERM): arm stopped", "cat-1"))
    assert d == "[    1.2 s] ALIGN cat-1: FAULT: terminated (SIGTERM): arm stopped"
    d = describe(_tr("APPROACH", "block skipped", "SELECT", "cannot reach", "cat-2"))
    assert d == "[    1.2 s] APPROACH cat-2: block skipped: cannot reach"
    for quiet in (_tr("INIT", "ok", "HOME"), _tr("LIFT", "ok", "TRANSPORT", block="cat-1")):
        assert describe(quiet) is None


def test_show_progress_readable_or_json(tmp_path: Path) -> None:
    log = logging.getLogger("picker.task")
    for json_lines in (False, True):
        out = tmp_path / f"{json_lines}.txt"
        with out.open("w") as stream:
            h = show_progress(json_lines=json_lines, stream=stream)
            for tr in (_tr("INIT", "ok", "HOME"), _tr("SELECT", "next block", "APPROACH", "x")):
                log.info(json.dumps(tr), extra={"transition": tr})
            log.removeHandler(h)
        lines = out.read_text().splitlines()
        if json_lines:
            assert [json.loads(s)["from"] for s in lines] == ["INIT", "SELECT"]
        else:
            assert lines == ["[    1.2 s] SELECT: x"]


def test_report_table_says_its_time_base() -> None:
    r = RunReport(blocks=[BlockReport("cat-1", "cat", "cat bin", (0.2, 0.0), "placed")])
    r.sim_s = 20.5
    assert "sim s" in r.table() and r.table().splitlines()[-1].endswith("in 20.5 simulated s")
    r.time_base = "wall"
    assert r.table().splitlines()[-1].endswith("in 20.5 s") and "sim s" not in r.table()
    assert r.to_json()["time_base"] == "wall"


def _modules_after(argv: list[str], tmp_path: Path) -> tuple[int, set[str]]:
    code = (
        "import sys\nfrom picker.cli import main\n"
        f"try:\n    rc = main({argv!r})\nexcept SystemExit as e:\n    rc = e.code\n"
        "print(rc, ' '.join(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('torch', 'torchvision', 'rerun'))))"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    rc, _, mods = res.stdout.strip().splitlines()[-1].partition(" ")
    return int(rc), set(mods.split())


def test_graph_and_option_typos_do_not_import_torch(tmp_path: Path) -> None:
    rc, mods = _modules_after(["run", "--graph", str(tmp_path / "s.mmd")], tmp_path)
    assert rc == 0 and (tmp_path / "s.mmd").exists()
    assert not mods, mods
    rc, mods = _modules_after(["run", "--cuont", "2"], tmp_path)
    assert rc == 2 and not mods, mods


@pytest.mark.parametrize("quiet", [True, False])
def test_quiet_silences_the_drivers_retry_warnings(quiet: bool) -> None:
    """--quiet: only the report; a warning of the bus driver (a retried read) is not
    printed by Python's last-resort handler either. Without it the warning shows. (A child
    process: pytest's own log capture would stand in for the last-resort handler.)"""
    code = (
        "import logging; from picker.cli.run import configure_logging; "
        f"configure_logging({quiet}, False); "
        "logging.getLogger('picker.hardware.bus').warning('servo 1: retry 1 of 3')"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert ("retry 1 of 3" in r.stderr) is not quiet, r.stderr


def test_the_task_and_the_truth_detector_import_no_torch() -> None:
    """--detector truth runs the whole task without the network: nothing on its path
    imports torch (the Detection record lives apart from the detector)."""
    code = (
        "import sys, picker.task.launch, picker.task.machine, picker.task.resume, "
        "picker.rigs.sim, picker.rigs.hil, picker.rigs.truth_detector; "
        "print('torch' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"
