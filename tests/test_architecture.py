"""The code base's shape: layers point one way (import-linter contracts in pyproject.toml),
and modules stay small."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LINT = shutil.which("lint-imports", path=str(Path(sys.executable).parent))


@pytest.mark.skipif(LINT is None, reason="import-linter is not installed (pip install -e '.[dev]')")
def test_import_contracts_are_kept() -> None:
    r = subprocess.run([LINT], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "2 kept, 0 broken" in r.stdout


@pytest.mark.skipif(LINT is None, reason="import-linter is not installed (pip install -e '.[dev]')")
def test_a_broken_layer_fails(tmp_path: Path) -> None:
    """The checker sees real imports: with the CLI put below the simulator it fails."""
    cfg = tmp_path / "contracts.ini"
    cfg.write_text(
        "[importlinter]\nroot_package = picker\n\n"
        "[importlinter:contract:upside-down]\nname = upside down\ntype = layers\n"
        "layers =\n    picker.sim\n    picker.cli\n"
    )
    r = subprocess.run(
        [LINT, "--config", str(cfg)], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 1
    assert "picker.cli" in r.stdout and "BROKEN" in r.stdout


def test_modules_stay_small() -> None:
    """One concept per file: no module of the package over about 400 lines."""
    big = {
        str(p.relative_to(ROOT)): n
        for p in (ROOT / "picker").rglob("*.py")
        if (n := len(p.read_text().splitlines())) > 450
    }
    assert not big, f"modules over 450 lines: {big}"
