"""The task and its recorder ask what a backend can do through small protocols
(``TruthSource``, ``WorldSource``, ``SteppedClock`` in picker.interfaces), not by sniffing
attributes with ``hasattr``/``getattr``."""

from __future__ import annotations

import inspect
import re
from types import SimpleNamespace

import pytest

import picker.task.launch
import picker.viz.task_log
from picker.clock import SimClock, WallClock
from picker.errors import PickerError
from picker.interfaces import SteppedClock, TruthSource, WorldSource
from picker.rigs.sim import make_rig
from picker.task.config import TaskConfig
from picker.task.launch import load_detector


def test_the_simulated_rig_satisfies_the_truth_protocols() -> None:
    rig = make_rig(None, 1)
    assert isinstance(rig.camera, TruthSource) and isinstance(rig, WorldSource)
    assert isinstance(rig.clock, SteppedClock) and isinstance(SimClock(), SteppedClock)
    assert not isinstance(WallClock(), SteppedClock)
    assert not isinstance(SimpleNamespace(read=lambda: None), TruthSource)


def test_truth_detector_needs_a_truth_source() -> None:
    rig = SimpleNamespace(camera=SimpleNamespace(read=lambda: None, paced=True))
    with pytest.raises(PickerError, match="--detector truth needs a simulated camera"):
        load_detector("truth", rig)  # type: ignore[arg-type]
    with pytest.raises(PickerError, match="--detector truth needs a simulated camera"):
        load_detector("truth")
    assert load_detector("truth", make_rig(None, 1)).detect is not None


@pytest.mark.parametrize("module", [picker.task.launch, picker.viz.task_log])
def test_no_backend_sniffing(module) -> None:
    assert not re.search(r"\b(hasattr|getattr)\(", inspect.getsource(module))


def test_task_config_has_no_dead_max_blocks() -> None:
    assert "max_blocks" not in TaskConfig.__dataclass_fields__
