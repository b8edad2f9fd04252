"""Shared fixtures. ``REFDATA`` is ../shared/refdata (present in CI and dev checkouts only)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REFDATA = ROOT.parent / "shared" / "refdata"


@pytest.fixture
def refdata() -> Path:
    if not REFDATA.is_dir():
        pytest.skip("../shared/refdata is not present (it is only in CI and dev checkouts)")
    return REFDATA
