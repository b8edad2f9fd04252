"""The fine phase's step rule (picker.visual_servo.fine_phase), the phases recorded on each
step, and the alignment's speed on a trial that was slow before."""

from __future__ import annotations

import numpy as np
import pytest

from picker.bench.align import bench_trial
from picker.bench.trials import align_config
from picker.visual_servo.align_result import AlignOutcome, AlignResult, AlignStep
from picker.visual_servo.fine_phase import (
    PHASES,
    fine_tick_step,
    phase_durations,
    rest_noise_px,
)

TICK = np.full(2, 0.01)
LIMITS = (-np.ones(2), np.ones(2))


def _rest(n: int, sd: float, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.normal(0.0, sd, (4, 2)) for _ in range(n)]


def test_rest_noise_is_the_standard_error_of_the_mean() -> None:
    rest = _rest(400, 0.3)
    assert rest_noise_px(rest) == pytest.approx(0.3 / np.sqrt(400), rel=0.1)
    assert rest_noise_px(rest[:1]) == 0.0  # one frame: no spread to measure
    assert rest_noise_px([np.ones((4, 2))] * 4) == 0.0  # a noiseless camera


def test_a_step_is_taken_only_when_its_gain_beats_the_noise() -> None:
    J = np.eye(2)  # 1 normalized unit per rad; a tick is 0.01
    e = np.array([-0.024, 0.0])  # 2.4 ticks off on joint 0: the goal is 2 ticks away
    q = np.zeros(2)
    # err 2.4 px: the step to 0.02 leaves 0.4 px, a gain of 2 px
    step = fine_tick_step(J, e, 2.4, q, TICK, LIMITS, 1e-6, [np.zeros((4, 2))] * 4, 0.3, 1.0)
    assert step is not None and np.allclose(step, [0.02, 0.0])
    # within the goal: hold (the hold can complete), however good the step would be
    assert fine_tick_step(J, e, 0.29, q, TICK, LIMITS, 1e-6, [], 0.3, 1.0) is None
    # a 0.9-tick error: the best goal is 1 tick, gain err * (1 - 0.1/0.9) = 0.4 px; with
    # frames whose mean is uncertain by more than that, hold and average on
    e_small = np.array([-0.009, 0.0])
    noisy = _rest(4, 1.2)
    assert rest_noise_px(noisy) > 0.4
    assert fine_tick_step(J, e_small, 0.45, q, TICK, LIMITS, 1e-6, noisy, 0.3, 1.0) is None
    # the same step with a quiet average is taken
    quiet = _rest(4, 0.05)
    step = fine_tick_step(J, e_small, 0.45, q, TICK, LIMITS, 1e-6, quiet, 0.3, 1.0)
    assert step is not None and np.allclose(step, [0.01, 0.0])
    # already on the best tick: no step
    assert (
        fine_tick_step(J, np.array([-0.004, 0.0]), 0.4, q, TICK, LIMITS, 1e-6, quiet, 0.3, 1.0)
        is None
    )


def test_phase_durations_add_up_to_the_alignment() -> None:
    def step(t: float, phase: str) -> AlignStep:
        return AlignStep(t, np.zeros((4, 2)), 1.0, np.zeros(4), np.zeros(4), phase)

    steps = [step(0.0, "coarse"), step(0.5, "coarse"), step(1.0, "servo"), step(1.25, "fine")]
    r = AlignResult(AlignOutcome.ALIGNED, "", np.zeros((4, 2)), steps, 0.0, 1.5)
    d = phase_durations(r)
    assert list(d) == list(PHASES)
    assert d == {"coarse": 1.0, "servo": 0.25, "fine": 0.25}
    assert sum(d.values()) == pytest.approx(r.duration_s)


@pytest.mark.parametrize(("arm", "seed"), [("arm5", 2), ("arm4", 1)])
def test_slow_bench_trials_now_align_within_two_seconds(arm: str, seed: int) -> None:
    """bench align's trial (0.3 px noise, perturbed models, jittered start): arm5 seed 2
    took 4.467 s and arm4 seed 1 2.467 s before (the fine phase re-rolled noise-sized
    steps; the servo phase ran at lambda ~1.5-2); now under 2 s, sub-pixel, every phase
    recorded in order."""
    tr = bench_trial(seed, arm, align_config())
    r = tr.result
    assert r.converged, r.reason
    assert r.duration_s <= 2.0
    assert tr.true_final_rms_px < 0.5
    phases = [s.phase for s in r.steps]
    assert phases[0] == "coarse" and phases[-1] == "fine"
    firsts = [phases.index(p) for p in PHASES]
    assert firsts == sorted(firsts)  # coarse, then servo, then fine
    assert sum(phase_durations(r).values()) == pytest.approx(r.duration_s)


def test_a_tick_goal_at_a_limit_between_ticks_is_the_tick_inside_it() -> None:
    """arm4's wrist_pitch ends at 2.0 rad, 1303.9 ticks: a goal clipped to 2.0 is no tick
    the servo can hold, so it stops a tick short and the fine phase, waiting for it to
    arrive, never averaged a frame (bench align arm4 seed 164: 10 s at 3.2 px)."""
    from picker.visual_servo.ticks import best_tick_goal, same_ticks

    tick = np.full(2, 2 * np.pi / 4096)
    q = np.array([0.0, round(1.99 / tick[1]) * tick[1]])
    e = np.array([0.0, -1.0])  # asks joint 1 for +1 rad: far past its limit
    g = best_tick_goal(np.eye(2), e, q, tick, np.array([-1.0, -2.0]), np.array([1.0, 2.0]), 1e-6)
    assert g[1] <= 2.0 and 2.0 - g[1] < tick[1]  # the last tick inside the limit
    assert same_ticks(g, np.round(g / tick) * tick, tick)  # on the grid
    lo = best_tick_goal(np.eye(2), -e, -q, tick, np.array([-1.0, -2.0]), np.array([1.0, 2.0]), 1e-6)
    np.testing.assert_allclose(lo, -g)  # the lower limit alike


@pytest.mark.parametrize(
    ("seed", "floor", "shape"),
    [(164, False, True), (54, True, False), (54, False, True)],
)
def test_arm4_bench_trials_that_timed_out_now_align(seed: int, floor: bool, shape: bool) -> None:
    """The 4 timeouts of bench align's 200 arm4 trials: seed 164 waited on a goal past the
    wrist's limit (the grid fix above); seed 54 held at its tick floor (no tick step worth
    taking) over tol_px and, with s* as the models drew it (``shape_from_image`` off), ends
    there, within floor_tol_px, the figure saying so. With s* in the shape the arm can
    show (the default) it aligns within tol_px: 0.49 px true against that s*, 0.60 px
    against the models'."""
    from picker.visual_servo.align_result import FLOOR_REASON

    cfg = align_config(shape_from_image=shape)
    tr = bench_trial(seed, "arm4", cfg)
    r = tr.result
    assert r.converged, r.reason
    assert r.reason.startswith(FLOOR_REASON) is floor, r.reason
    assert r.duration_s <= 3.0
    assert tr.true_final_rms_px < (cfg.floor_tol_px if floor else cfg.tol_px)
    if floor:  # over the floor_frames frames at rest: the arm did not move
        rest = r.steps[-cfg.floor_frames :]
        assert all(np.array_equal(s.q, rest[0].q) for s in rest)
        assert r.final_error_px > cfg.tol_px


def test_figure_marks_where_each_phase_begins() -> None:
    from picker.viz.align_plot import error_image

    ts = np.linspace(0.0, 3.0, 91)
    phase = ["coarse" if t < 1.0 else "servo" if t < 2.0 else "fine" for t in ts]
    steps = [
        AlignStep(t, np.zeros((4, 2)), 30.0 * np.exp(-t), np.zeros(4), np.zeros(4), p)
        for t, p in zip(ts, phase, strict=True)
    ]
    r = AlignResult(AlignOutcome.ALIGNED, "", np.zeros((4, 2)), steps, 0.0, 3.0)
    img = error_image(r)
    grey = np.all(img == 170, axis=2)
    cols = np.flatnonzero(grey.sum(axis=0) > 0.5 * img.shape[0])
    # three phase lines: at t = 0, the first servo step and the first fine step
    groups = np.split(cols, np.flatnonzero(np.diff(cols) > 1) + 1)
    assert len(groups) == 3
    x = [int(g[0]) for g in groups]
    left, width = 60, img.shape[1] - 60 - 20
    t_line = [(xi - left) / width * 3.0 for xi in x]
    first = [ts[phase.index(p)] for p in PHASES]
    np.testing.assert_allclose(t_line, first, atol=3.0 / width * 1.5)
