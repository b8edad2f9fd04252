"""Scene files and world placement."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from picker.errors import ConfigError
from picker.paths import data_path
from picker.sim.scene import load_scene
from picker.sim.world import PlacementError, make_world

DEFAULT = data_path("sim", "default.toml")


def test_default_scene() -> None:
    s = load_scene(DEFAULT)
    assert len(s.classes) >= 3 and {"cat", "fish", "bird"} <= set(s.classes)
    assert s.block_side == pytest.approx(0.03) and s.fiducial_side == pytest.approx(0.006)
    assert {b.label for b in s.bins} == set(s.classes)


@pytest.mark.parametrize("seed", range(20))
def test_placement_is_non_overlapping_and_inside_region(seed: int) -> None:
    s = load_scene(DEFAULT)
    w = make_world(s, seed)
    assert s.block_count[0] <= len(w.blocks) <= s.block_count[1]
    xy = np.array([b.T_world_block[:2, 3] for b in w.blocks])
    assert np.all((xy[:, 0] >= s.region_x[0]) & (xy[:, 0] <= s.region_x[1]))
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy))
    assert d.min() >= s.block_side * math.sqrt(2) + s.min_gap - 1e-12
    for b in w.blocks:
        assert b.T_world_block[2, 3] == pytest.approx(s.block_side)  # resting on the table


def test_same_seed_same_world() -> None:
    s = load_scene(DEFAULT)
    a, b = make_world(s, 7), make_world(s, 7)
    assert [x.label for x in a.blocks] == [x.label for x in b.blocks]
    np.testing.assert_array_equal(a.blocks[0].T_world_block, b.blocks[0].T_world_block)
    assert [x.label for x in make_world(s, 8).blocks] != [
        x.label for x in a.blocks
    ] or not np.array_equal(make_world(s, 8).blocks[0].T_world_block, a.blocks[0].T_world_block)


def _scene(tmp_path: Path, old: str, new: str) -> Path:
    text = DEFAULT.read_text()
    assert old in text, old
    p = tmp_path / "scene.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        (
            'classes = ["cat", "fish", "bird", "turtle"]',
            'classes = ["cat", "dragon"]',
            r"blocks.classes: expected a class with a photo in \[blocks.faces\] or one of the "
            r"procedural glyphs \['bird', 'cat', 'fish', 'turtle'\], got 'dragon'",
        ),
        ('label = "cat"', 'label = "cow"', r"bin\[0\].label"),
        ("side = 0.03 ", "side = 0.01 ", "do not fit"),
        ("color = [40, 110, 200]", "color = [40, 110]", r"bin\[0\].color"),
        ("region_y = [-0.08, 0.08]", "region_y = [0.08, -0.08]", "blocks.region_y"),
        ('description = "arm4"', 'description = "arm9"', "hardware/arm9.toml"),
        ("count = [3, 5]", 'count = "many"', "blocks.count"),
    ],
)
def test_bad_scene_names_file_and_key(tmp_path: Path, old: str, new: str, match: str) -> None:
    p = _scene(tmp_path, old, new)
    with pytest.raises(ConfigError, match=match) as e:
        load_scene(p)
    assert str(p) in str(e.value)


def test_overfull_region_is_reported(tmp_path: Path) -> None:
    p = _scene(tmp_path, "count = [3, 5]", "count = 40")
    with pytest.raises(PlacementError, match="could not place 40 blocks"):
        make_world(load_scene(p), 0)


def test_missing_scene(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="scene file not found"):
        load_scene(tmp_path / "none.toml")
