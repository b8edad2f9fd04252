"""Shared fixtures. ``REFDATA`` is ../shared/refdata (present in CI and dev checkouts only)."""

from __future__ import annotations

import json
from pathlib import Path

import dynamixel_sdk as sdk
import pytest

ROOT = Path(__file__).resolve().parents[1]
REFDATA = ROOT.parent / "shared" / "refdata"


@pytest.fixture
def refdata() -> Path:
    if not REFDATA.is_dir():
        pytest.skip("../shared/refdata is not present (it is only in CI and dev checkouts)")
    return REFDATA


@pytest.fixture(scope="module")
def emanual() -> dict:
    """The e-Manual's example packets (refdata), skipping where refdata is absent."""
    path = REFDATA / "dynamixel" / "packets_emanual.json"
    if not path.is_file():
        pytest.skip("../shared/refdata not present (only in CI and dev checkouts)")
    return json.loads(path.read_text())


@pytest.fixture(autouse=True)
def sdk_latency_allowance(monkeypatch: pytest.MonkeyPatch) -> None:
    """Give the SDK's status timeout room for a loaded CI machine.

    The SDK waits 2 x LATENCY_TIMER + 2 ms (34 ms) for a status packet, sized for a USB
    adapter's 16 ms latency. Here the SDK's busy-wait loop and the emulator's thread share
    the CPU and the GIL; on a loaded machine an answer can take longer than that. 100 ms
    (a 202 ms timeout): at 40 ms a P2 Sync Read of five servos still timed out once in a
    clean-clone ``make test`` with nothing else running.
    """
    monkeypatch.setattr(sdk.port_handler, "LATENCY_TIMER", 100)


@pytest.fixture(scope="module")
def one_torch_thread():
    """torch on one thread for a module's tests: on a 2-core machine shared with other jobs
    one thread ran the detector several times faster than two."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
