"""``run_trial`` returns its rig open (the caller closes it) but closes a rig it built when
the trial fails, so ``servo align`` and the benches leak no rig on an error."""

from __future__ import annotations

import pytest

import picker.bench.trials as trials
from picker.bench.trials import run_trial


def test_a_failed_trial_closes_the_rig_it_built(monkeypatch: pytest.MonkeyPatch) -> None:
    closed: list[bool] = []
    real = trials.open_sim_rig

    def spy(*args, **kwargs):
        rig = real(*args, **kwargs)
        close = rig.close
        rig.close = lambda: (closed.append(True), close())[1]
        return rig

    monkeypatch.setattr(trials, "open_sim_rig", spy)
    with pytest.raises(ValueError, match="is not the scene's fiducial square"):
        run_trial(0, config=trials.AlignConfig(square_side=0.5))
    assert closed == [True]
