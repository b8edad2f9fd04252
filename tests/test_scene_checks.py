"""Scene files that describe an impossible table are refused at load, naming what is wrong:
blocks off the table or out of reach, bins off the table, a class with no bin, two bins
with one name."""

from __future__ import annotations

from pathlib import Path

import pytest

from picker.errors import ConfigError
from picker.paths import data_path
from picker.sim.scene import load_scene, reach_radius

DEFAULT = data_path("sim", "default.toml")
_TEXT = DEFAULT.read_text()
_TURTLE_BIN = _TEXT[_TEXT.index('[[bin]]\nname = "turtle bin"') : _TEXT.index("[lighting]")]


def _scene(tmp_path: Path, *edits: tuple[str, str]) -> Path:
    text = _TEXT
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    p = tmp_path / "scene.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("edits", "match"),
    [
        (
            [("region_x = [0.15, 0.25]", "region_x = [0.15, 0.40]")],
            r"blocks.region_x/region_y.*a block at \(0.400, -0.080\) m would lie off the 0.7 x "
            r"0.7 m table",
        ),
        (
            [("size = [0.7, 0.7]", "size = [1.0, 1.0]"),
             ("region_x = [0.15, 0.25]", "region_x = [0.15, 0.34]")],
            r"a block at \(0.340, -0.080\) m, 0.349 m from the base, is beyond the reach of arm4",
        ),
        (
            [("center = [0.06, 0.20]", "center = [0.06, 0.34]")],
            r"bin\[0\].center.*'cat bin' at \(0.060, 0.340\) m does not lie on the 0.7 x 0.7 m",
        ),
        ([(_TURTLE_BIN, "")], r"bin: no bin for the class\(es\) turtle"),
        ([('name = "fish bin"', 'name = "cat bin"')], r"bin\[1\].name: two bins are named 'cat"),
    ],
)  # fmt: skip
def test_impossible_table_is_refused_naming_it(tmp_path: Path, edits, match: str) -> None:
    p = _scene(tmp_path, *edits)
    with pytest.raises(ConfigError, match=match) as e:
        load_scene(p)
    assert str(p) in str(e.value)


def test_reach_bound_holds_the_reachable_and_refuses_the_rest() -> None:
    """The bound is an upper bound close to the arm's true reach (IK finds a downward grasp
    at 0.30 m on both arms and none at 0.32 m)."""
    for arm in ("arm4", "arm5"):
        r = reach_radius(arm, 0.015)
        assert 0.30 < r < 0.33


def test_default_scene_still_loads() -> None:
    s = load_scene(DEFAULT)
    assert [b.capacity for b in s.bins] == [None] * 4


def test_bin_capacity_beyond_its_floor_is_refused(tmp_path: Path) -> None:
    p = _scene(tmp_path, ("size = [0.08, 0.08]", "size = [0.08, 0.08]\ncapacity = 5"))
    with pytest.raises(ConfigError, match=r"bin\[0\].capacity: 5 blocks of 0.03 m .*at most 4"):
        load_scene(p)
    ok = _scene(tmp_path, ("size = [0.08, 0.08]", "size = [0.08, 0.08]\ncapacity = 2"))
    assert load_scene(ok).bins[0].capacity == 2
