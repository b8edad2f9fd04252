"""Resuming a run from its report: the report on disk after every block, the placed blocks
kept (and not moved again), the rest placed, each block once; bad report files refused.

A simulated world lives in its process, so a resume on a fresh simulated rig puts the
world back as the report left it (picker.task.resume); the tests end the first run with a
fault or ``--count``, then resume on a fresh rig of the same seed, as a new process would.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from picker.cli import main
from picker.paths import default_scene_path
from picker.rigs.sim import make_rig
from picker.sim.scene import load_scene
from picker.task.config import Table, TaskConfig
from picker.task.launch import make_request, resume_task, run_task
from picker.task.resume import RunContext
from picker.task.states import State


class _AtState:
    """A listener that calls ``act`` the ``n``-th time the machine enters ``state``."""

    def __init__(self, state: State, n: int, act) -> None:
        self.state, self.n, self.act, self.seen = state, n, act, 0

    def transition(self, t, src, event, dst, reason) -> None:
        if State(dst) is self.state:
            self.seen += 1
            if self.seen == self.n:
                self.act()

    def frame(self, frame, rig) -> None: ...
    def detections(self, frame, dets) -> None: ...
    def alignment(self, block, result) -> None: ...


def _bins_by_class(rig) -> dict[str, str]:
    return {b.label: b.name for b in rig.scene.bins}


def test_resume_continues_a_faulted_run(tmp_path: Path) -> None:
    """A servo alarm while the second block is lifted: FAULT, one block placed, the report
    on disk already had it placed before the fault. Resumed on a fresh rig: the held block
    dropped where the gripper was, every feasible block placed, each once, the first one
    never moved again."""
    scene = replace(load_scene(default_scene_path()), block_count=(3, 3))
    cfg = TaskConfig(survey_yaws=(0.0, 0.45))
    report_path = tmp_path / "report.json"
    rig = make_rig(scene, 3)
    table = Table.from_scene(scene)
    on_disk = []

    def alarm() -> None:
        on_disk.append(json.loads(report_path.read_text()))
        rig.arm.inject_alarm(2, "overload")

    first = run_task(
        rig, table, make_request(table, None, None, None), "truth", cfg=cfg,
        listener=_AtState(State.LIFT, 2, alarm), report_path=report_path,
    )  # fmt: skip
    assert first.report.state == "FAULT" and first.exit_code == 3
    assert [b["outcome"] for b in on_disk[0]["blocks"]].count("placed") == 1  # written then
    doc = json.loads(report_path.read_text())
    assert doc["state"] == "FAULT" and sum(w["held"] for w in doc["world"]) == 1
    placed_first = {b.id: b.T_world_block.copy() for b in rig.world.blocks if b.in_bin}
    assert len(placed_first) == 1

    rig2 = make_rig(scene, 3)  # a fresh process: the world as make_world drew it
    res = resume_task(
        rig2, table, make_request(table, None, None, None), report_path, "truth", cfg=cfg,
        save_to=tmp_path / "resumed.json",
    )  # fmt: skip
    r = res.report
    assert r.state == "DONE", r.table()
    for bid, T in placed_first.items():  # not touched again
        np.testing.assert_allclose(rig2.world.block(bid).T_world_block, T, atol=1e-9)
    names = [b.name for b in r.blocks if b.outcome == "placed"]
    assert len(names) == len(set(names))
    feasible = [b for b in r.blocks if b.outcome != "infeasible"]
    assert all(b.outcome == "placed" for b in feasible), r.table()
    in_bins = [b for b in rig2.world.blocks if b.in_bin]
    assert len(in_bins) == len(names)  # each placed block is one block in a bin
    right = _bins_by_class(rig2)
    assert all(b.in_bin == right[b.label] for b in in_bins)
    assert any("holds 1 block(s); the report placed 1" in e for e in r.events), r.events
    saved = json.loads((tmp_path / "resumed.json").read_text())
    assert saved["resumed_from"] == str(report_path) and saved["placed"] == len(names)


def test_cli_resume_after_count_keeps_the_first_block(tmp_path: Path, capsys) -> None:
    """``picker run --count 1`` then ``--resume REPORT --count 2``: one more block placed,
    the first kept and reported; the resumed report names it once."""
    r1, r2 = tmp_path / "r1.json", tmp_path / "r2.json"
    base = ["run", "--sim", "--seed", "7", "--detector", "truth", "--quiet"]
    assert main([*base, "--count", "1", "--report", str(r1)]) == 0
    capsys.readouterr()
    first = [b["name"] for b in json.loads(r1.read_text())["blocks"] if b["outcome"] == "placed"]
    code = main([*base, "--count", "2", "--resume", str(r1), "--report", str(r2), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0, out
    placed = [b["name"] for b in out["blocks"] if b["outcome"] == "placed"]
    assert len(placed) == 2 and placed[0] == first[0] and len(set(placed)) == 2
    assert json.loads(r2.read_text())["placed"] == 2


@pytest.fixture(scope="module")
def good_report(tmp_path_factory) -> Path:
    """A report as a run of the default scene, seed 1, arm4 writes it (no run needed)."""
    path = tmp_path_factory.mktemp("resume") / "good.json"
    ctx = RunContext.of("sim", default_scene_path(), 1, "arm4")
    world = make_rig(None, 1).world
    from picker.task.resume import FORMAT, world_state

    doc = {"format": FORMAT, "run": ctx.__dict__, "state": "FAULT", "blocks": [],
           "world": world_state(world)}  # fmt: skip
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    "make, args, expected",
    [
        (lambda p: p.write_text('{"format": "picker-run-rep'), [], "damaged JSON"),
        (lambda p: p.write_bytes(b"\xff\xfe"), [], "damaged JSON"),
        (lambda p: p.write_text("[1, 2]"), [], "not a run report of picker run"),
        (None, ["--seed", "2"], "made by another run: seed 1 (this run: 2)"),
        (None, ["--seed", "1", "--arm", "arm5"], "arm 'arm4' (this run: 'arm5')"),
        (None, ["--seed", "1", "--hil"], "backend 'sim' (this run: 'hil')"),
        (None, ["--seed", "1", "--scene", "OTHER"], "scene_sha256"),
    ],
)
def test_a_bad_or_mismatched_report_is_refused(
    make, args, expected, good_report: Path, tmp_path: Path, capsys
) -> None:
    path = good_report
    if make is not None:
        path = tmp_path / "bad.json"
        make(path)
    if "OTHER" in args:
        other = tmp_path / "other.toml"
        other.write_text(default_scene_path().read_text() + "\n# another table\n")
        args = [a if a != "OTHER" else str(other) for a in args]
    code = main(["run", *args, "--detector", "truth", "--resume", str(path), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and expected in err, err
    assert "Traceback" not in err


def test_a_report_of_another_truth_is_refused(tmp_path: Path, capsys) -> None:
    """The report records the truth the simulated hardware was built to (the file and its
    hash, or "random" and the drawn truth's hash); a resume on other hardware is refused
    (the earlier run's blocks lie where that hardware put them), the same file elsewhere
    is not."""
    from picker.paths import data_path
    from picker.rigs.sim import rig_truth
    from picker.task.launch import check_resume
    from picker.task.resume import FORMAT, world_state

    worn = data_path("sim", "truths", "worn_arm.toml")
    scene = load_scene(default_scene_path())
    ctx = RunContext.of(
        "sim", default_scene_path(), 1, "arm4", rig_truth(str(worn), scene, None, 1)
    )
    assert ctx.truth == str(worn) and ctx.truth_sha256 is not None
    doc = {"format": FORMAT, "run": ctx.__dict__, "state": "FAULT", "blocks": [],
           "world": world_state(make_rig(None, 1).world)}  # fmt: skip
    report = tmp_path / "r.json"
    report.write_text(json.dumps(doc))
    base = ["run", "--sim", "--seed", "1", "--detector", "truth", "--resume", str(report)]
    for extra, words in [
        ([], f"truth {str(worn)!r} (this run: None)"),
        (["--truth", "random"], "(this run: 'random')"),
    ]:
        assert main([*base, *extra, "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "made by another run" in err and words in err, err
    # the same truth file under another path: the same hardware
    copy = tmp_path / "worn.toml"
    copy.write_bytes(worn.read_bytes())
    same = RunContext.of(
        "sim", default_scene_path(), 1, "arm4", rig_truth(str(copy), scene, None, 1)
    )
    check_resume(report, same)
    # a drawn truth: the seed and the draw's hash
    drawn = RunContext.of(
        "sim", default_scene_path(), 1, "arm4", rig_truth("random", scene, None, 1)
    )
    assert drawn.truth == "random"
    assert drawn == RunContext.of(
        "sim", default_scene_path(), 1, "arm4", rig_truth("random", scene, None, 1)
    )
    assert (
        drawn.truth_sha256
        != RunContext.of(
            "sim", default_scene_path(), 2, "arm4", rig_truth("random", scene, None, 2)
        ).truth_sha256
    )
