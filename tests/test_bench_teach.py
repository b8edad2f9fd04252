"""``picker bench teach``: one teach end to end on the photo-faced scene, timed and scored.

Tiny settings (a few images and steps): the figures are checked for what they mean, not for
a trained model's quality (the bench's targets are for its defaults)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from picker.bench.teach import TARGETS, bench_teach
from picker.cli import main
from picker.detection.teach import TeachOptions

FACES = Path(__file__).parent / "data" / "faces" / "scene.toml"


def test_bench_teach_reports_the_teach_it_ran(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    opts = TeachOptions(
        images=3, heldout=2, detector_steps=2, batch_size=2, classifier_steps=3,
        classifier_batch=16, class_views=1, progress=False,
    )  # fmt: skip
    r = bench_teach(FACES, "models/blocks", opts, tmp_path / "root", command="bench teach")
    assert r["classes"] == ["astronaut", "camera", "chelsea", "rocket"]
    assert r["images"] == 2  # the held-out render
    assert 0.0 <= r["map50"] <= 1.0
    assert r["class_accuracy"] is None or 0.0 <= r["class_accuracy"] <= 1.0  # None: no match
    assert set(r["stage_s"]) >= {"render", "heldout", "detector", "classifier"}
    assert r["teach_s"] >= r["render_s"] > 0  # the whole teach includes its rendering
    assert r["teach_s_over_render_s"] == pytest.approx(r["teach_s"] / r["render_s"], rel=0.05)
    met = (
        r["map50"] >= TARGETS["map50"]
        and (r["class_accuracy"] or 0.0) >= TARGETS["class_accuracy"]
        and r["teach_s"] <= TARGETS["teach_s"]
    )
    assert r["targets_met"] is met
    assert list((tmp_path / "root").iterdir()) == []  # fresh folder, removed afterwards


def test_bench_teach_names_a_bad_scene(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "nope.toml"
    rc = main(["bench", "teach", "--scene", str(bad), "--root", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and "nope.toml" in err and "Traceback" not in err
