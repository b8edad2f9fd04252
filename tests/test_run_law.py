"""``picker run --law NAME``: the task's alignment runs the law named on the command line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from picker.cli import main
from picker.paths import default_scene_path
from picker.sim.scene import load_scene
from picker.task.alignment import task_align_config
from picker.task.config import Table, TaskConfig
from picker.visual_servo.align import Aligner
from picker.visual_servo.law_pi import PiLaw
from picker.visual_servo.law_registry import LAW_NAMES


def test_run_law_pi_places_a_block_with_the_pi_law(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``picker run --sim --seed 1 --count 1 --law pi`` places its block, and every
    alignment of the run was an Aligner driving a PiLaw (not the default IBVS)."""
    laws: list[object] = []
    configs: list[str] = []
    run = Aligner.run

    def spy(self: Aligner, *args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        laws.append(self.law)
        configs.append(self.cfg.law)
        return run(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(Aligner, "run", spy)
    argv = ["run", "--sim", "--seed", "1", "--count", "1", "--law", "pi", "--detector", "truth"]
    code = main([*argv, "--json", "--quiet", "--report", str(tmp_path / "r.json")])
    r = json.loads(capsys.readouterr().out)
    assert code == 0 and r["placed"] == 1, r
    assert laws, "no alignment ran"
    assert all(isinstance(law, PiLaw) for law in laws), laws
    assert set(configs) == {"pi"}


def test_run_law_default_is_the_registry_default_and_a_bad_name_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Without --law the task keeps the registry's default law (ibvs); an unknown name is
    refused by argparse (exit 2) naming the choices."""
    assert TaskConfig().align_law == LAW_NAMES[0] == "ibvs"
    with pytest.raises(SystemExit) as e:
        main(["run", "--sim", "--law", "pid", "--report", str(tmp_path / "r.json")])
    assert e.value.code == 2
    assert "invalid choice: 'pid'" in capsys.readouterr().err


def test_task_align_config_carries_the_task_law() -> None:
    """The task's AlignConfig has the TaskConfig's law; a TaskConfig with an unknown law
    is a ValueError naming the field."""
    table = Table.from_scene(load_scene(default_scene_path()))
    for name in LAW_NAMES:
        assert task_align_config(table, TaskConfig(align_law=name)).law == name
    with pytest.raises(ValueError, match="TaskConfig.align_law: unknown alignment law 'pid'"):
        TaskConfig(align_law="pid")
