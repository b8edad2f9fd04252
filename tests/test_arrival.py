"""One arrival rule for every arm: :func:`picker.interfaces.wait_until_arrived`.

Both arms' ``move_to`` used to carry their own loop (``>`` a timeout on one, ``>=`` on the
other); the comparisons are now stated once and tested here on a scripted arm.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from picker.clock import SimClock
from picker.errors import MotionTimeoutError
from picker.interfaces import wait_until_arrived

NAMES = ("waist", "shoulder")


def _samples(*rows: tuple[float, float, bool]):
    """A scripted arm: each call returns the next (q0, q1, moving); the last one repeats."""
    calls: list[int] = []

    def sample() -> tuple[np.ndarray, bool]:
        i = min(len(calls), len(rows) - 1)
        calls.append(i)
        q0, q1, moving = rows[i]
        return np.array([q0, q1]), moving

    return sample, calls


def test_within_tol_is_inclusive_and_needs_the_motion_stopped() -> None:
    clock = SimClock()
    sample, calls = _samples((0.0, 0.0, True), (0.5, 0.25, True), (0.5, 0.25, False))
    target = np.array([0.5, 0.5])
    pos = wait_until_arrived(sample, target, NAMES, clock, timeout=1.0, tol=0.25)
    np.testing.assert_array_equal(pos, [0.5, 0.25])  # exactly tol off: arrived
    assert len(calls) == 3  # but not while still moving


def test_timeout_is_inclusive_and_one_sample_is_always_taken() -> None:
    clock = SimClock()
    sample, calls = _samples((0.0, 0.5, False))
    with pytest.raises(MotionTimeoutError) as ei:
        wait_until_arrived(sample, np.array([0.4, 0.5]), NAMES, clock, timeout=0.0, tol=0.01)
    assert len(calls) == 1 and clock.now() == 0.0
    assert (ei.value.joint, ei.value.position, ei.value.target) == ("waist", 0.0, 0.4)
    clock = SimClock()
    sample, calls = _samples((0.0, 0.5, False))
    with pytest.raises(MotionTimeoutError):
        wait_until_arrived(sample, np.array([0.4, 0.5]), NAMES, clock, timeout=0.05, tol=0.01)
    # samples at 0, 0.01, ..., 0.05: the one taken at exactly the timeout ends it
    assert len(calls) == 6 and clock.now() == pytest.approx(0.05)


@pytest.mark.parametrize("module", ["picker.sim.arm", "picker.hardware.arm"])
def test_both_arms_wait_with_the_one_rule(module: str, monkeypatch) -> None:
    mod = importlib.import_module(module)
    seen = []

    def spy(*args, **kwargs):
        seen.append(kwargs)
        raise MotionTimeoutError("waist", 0.0, 1.0, kwargs["timeout"])

    monkeypatch.setattr(mod, "wait_until_arrived", spy)
    if module == "picker.sim.arm":
        from picker.rigs.sim import make_rig

        rig = make_rig(seed=3)
    else:
        from picker.rigs.hil import make_hil_rig

        rig = make_hil_rig(seed=3, latency_ms=40.0)
    with rig, pytest.raises(MotionTimeoutError):
        rig.arm.move_to(rig.q_home, timeout=0.5, tol=0.02)
    assert len(seen) == 1
    assert (seen[0]["timeout"], seen[0]["tol"]) == (0.5, 0.02)


@pytest.mark.parametrize(
    ("timeout", "tol"), [(float("nan"), 0.01), (1.0, float("nan")), (1.0, -0.01), (-1.0, 0.01)]
)
def test_a_timeout_or_tolerance_that_could_never_end_the_wait_is_refused(
    timeout: float, tol: float
) -> None:
    """A NaN timeout never ran out (the wait was endless); a NaN or negative tolerance
    was never met."""
    clock = SimClock()
    calls: list[int] = []

    def sample() -> tuple[np.ndarray, bool]:
        calls.append(1)
        assert len(calls) < 100, "the wait did not end"
        return np.array([0.0, 0.0]), False

    with pytest.raises(ValueError, match="finite number >= 0"):
        wait_until_arrived(sample, np.array([0.5, 0.0]), NAMES, clock, timeout=timeout, tol=tol)
    assert calls == []
