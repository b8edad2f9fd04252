"""Code hygiene of the calibration, camera and simulated-board modules: public names only
across modules (no ``other._attribute``, no ``from module import _name``: the board renderer
reached into the renderer's ``_ideal_px``/``_fixed``, the ChArUco detection into
``board._cache``), one name per concept, no dead code."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODULES = sorted(
    [
        *(ROOT / "picker" / "calibration").glob("*.py"),
        *(ROOT / "picker" / "camera").glob("*.py"),
        *(
            ROOT / "picker" / "sim" / n
            for n in ("boards.py", "render.py", "raster.py", "camera.py")
        ),
        *(ROOT / "picker" / "cli").glob("_calibrat*.py"),
        ROOT / "picker" / "cli" / "calibrate.py",
        ROOT / "picker" / "cli" / "camera.py",
        ROOT / "picker" / "kinematics.py",
    ]
)


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


#: Names without a public spelling in the library that defines them.
ALLOWED = {"argparse._SubParsersAction"}


def private_uses(path: Path) -> list[str]:
    """``what (line)`` for each private name used across an object or module boundary; a
    package's own ``_module`` (``picker.cli._calibration_sources``) is its to import."""
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module != "__future__":
            package = ROOT.joinpath(*node.module.split("."))
            found += [
                f"import {a.name} (line {node.lineno})"
                for a in node.names
                if _private(a.name) and not (package / f"{a.name}.py").is_file()
            ]
        elif isinstance(node, ast.Attribute) and _private(node.attr):
            owner = node.value
            if isinstance(owner, ast.Name) and owner.id in ("self", "cls", "other"):
                continue
            if ast.unparse(node) not in ALLOWED:
                found.append(f"{ast.unparse(node)} (line {node.lineno})")
    return found


def test_no_private_names_across_modules() -> None:
    found = [f"{p.relative_to(ROOT)}: {u}" for p in MODULES if p.is_file() for u in private_uses(p)]
    assert not found, "\n".join(found)


def test_the_check_sees_a_private_use(tmp_path: Path) -> None:
    p = tmp_path / "m.py"
    p.write_text("from a import _b\nx = renderer._ideal_px(1)\ny = self._ok\n")
    assert private_uses(p) == ["import _b (line 1)", "renderer._ideal_px (line 2)"]


def test_one_name_per_concept_for_detections() -> None:
    """``Detection`` is the block detector's (picker.detection.detector); a board found in
    an image is a ``BoardDetection``."""
    import picker.calibration.boards as boards

    assert hasattr(boards, "BoardDetection") and not hasattr(boards, "Detection")
    assert "BoardDetection" in boards.__all__


def test_dead_code_is_gone() -> None:
    """``apply_calibration`` had no caller (write_calibration edits the file itself); the
    calibration sources fell back to a ``picker.sim.rig`` that does not exist."""
    import picker.calibration.joints as joints

    assert not hasattr(joints, "apply_calibration")
    text = (ROOT / "picker" / "cli" / "_calibration_sources.py").read_text()
    assert "picker.sim.rig" not in text


def test_calibration_cli_functions_stay_short() -> None:
    """No function over 80 lines in the calibration CLI (cmd_hand_eye was 95 lines,
    register 111): each source of hand-eye views is its own function."""
    long = []
    for p in MODULES:
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1  # type: ignore[operator]
                if n > 80:
                    long.append(f"{p.relative_to(ROOT)}: {node.name} ({n} lines)")
    assert not long, long
