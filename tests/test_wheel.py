"""The installed wheel works outside the checkout (issue 15 item 4).

Builds the wheel from a copy of the source (so the checkout gets no ``build/``), installs it
into a fresh venv that reuses this environment's packages through a ``.pth`` file (nothing
is downloaded: ``--no-index``, ``--no-build-isolation``), and runs it from an empty folder.
Marked ``wheel`` (about 30-60 s on a loaded 2-core machine: one simulated pick with the
shipped detector); deselect with ``-m 'not wheel'``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHIPPED_MODEL = ("model.pt", "model.json", "classifier.pt", "README.md")
# Besides the detector's weights nothing in the wheel is large (code and small data files).
MAX_OTHER_BYTES = 200_000

pytestmark = pytest.mark.wheel


def _have_build_tools() -> bool:
    try:
        import setuptools  # noqa: F401
        import wheel  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.fixture(scope="module")
def wheel_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not _have_build_tools():
        pytest.skip("setuptools and wheel are not installed (the build runs offline)")
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    skip = shutil.ignore_patterns("__pycache__", "*.pyc", "checkpoint*.pt")
    for name in ("picker", "hardware", "calibration", "sim", "models", "rigs"):
        shutil.copytree(ROOT / name, src / name, ignore=skip)
    dist = tmp / "dist"
    cmd = [sys.executable, "-m", "pip", "wheel", ".", "--no-deps", "--no-build-isolation"]
    r = subprocess.run(
        [*cmd, "--no-index", "-q", "-w", str(dist)],
        cwd=src,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    (whl,) = dist.glob("picker-*.whl")
    return whl


@pytest.fixture(scope="module")
def installed(wheel_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv with only the wheel installed; dependencies come from this environment.

    The ``.pth`` names this environment's site-packages as a plain path (so its editable
    ``picker`` finder is not installed) and runs ``cmeel_pth`` (pinocchio's loader hook).
    """
    venv = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = Path(
        subprocess.run(
            [py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    deps = sysconfig.get_paths()["purelib"]
    lines = [deps]
    if (Path(deps) / "cmeel_pth").exists() or (Path(deps) / "cmeel_pth.py").exists():
        lines.append("import cmeel_pth")
    (site / "zz_picker_deps.pth").write_text("\n".join(lines) + "\n")
    r = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index"]
        + ["--ignore-installed", "-q", str(wheel_file)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return venv


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["OMP_NUM_THREADS"] = "1"  # a 2-core machine shared with other jobs
    return env


def test_wheel_ships_the_detector_and_nothing_else_large(wheel_file: Path) -> None:
    with zipfile.ZipFile(wheel_file) as z:
        infos = {i.filename: i.file_size for i in z.infolist()}
    model_dir = "picker-0.1.0.data/data/share/picker/models/blocks/"
    shipped = {n[len(model_dir) :] for n in infos if n.startswith(model_dir)}
    assert shipped == set(SHIPPED_MODEL)
    for name in SHIPPED_MODEL:
        assert infos[model_dir + name] == (ROOT / "models" / "blocks" / name).stat().st_size
    large = {n: s for n, s in infos.items() if s > MAX_OTHER_BYTES and not n.startswith(model_dir)}
    assert not large, f"large files in the wheel: {large}"
    assert any(n.endswith("share/picker/sim/default.toml") for n in infos)
    assert any(n.endswith("share/picker/calibration/sim_camera.yaml") for n in infos)
    for rig in ("sim_arm4", "hil_worn"):  # the example rig files, beside the data they name
        assert any(n.endswith(f"share/picker/rigs/{rig}/rig.toml") for n in infos), rig


def test_installed_wheel_places_a_block_with_the_shipped_detector(
    installed: Path, tmp_path: Path
) -> None:
    """``picker run --sim --count 1`` from an empty folder outside the checkout: the
    package, scene, camera, arm and the detector's weights all come from the install."""
    where = subprocess.run(
        [installed / "bin" / "python", "-c", "import picker; print(picker.__file__)"],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert Path(where).is_relative_to(installed), where
    r = subprocess.run(
        [installed / "bin" / "picker", "run", "--sim", "--count", "1", "--json", "--quiet"],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert "no such model folder" not in r.stderr
    assert r.returncode == 0, r.stderr[-3000:]  # the request (one block) is met
    report = json.loads(r.stdout)
    assert report["state"] == "DONE", report
    assert report["placed"] == 1, report
    placed = [b for b in report["blocks"] if b["outcome"] == "placed"]
    assert len(placed) == 1 and placed[0]["final_rms_px"] is not None


def test_installed_wheel_runs_a_shipped_rig_file(installed: Path, tmp_path: Path) -> None:
    """``picker run --rig rigs/sim_arm4/rig.toml`` from an empty folder: the rig file comes
    from the install, and the paths in it (relative to it) find the installed data."""
    argv = ["run", "--rig", "rigs/sim_arm4/rig.toml", "--count", "1", "--detector", "truth"]
    r = subprocess.run(
        [installed / "bin" / "picker", *argv, "--json", "--quiet"],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(r.stdout)["placed"] == 1
