"""The code base's shape: layers point one way (import-linter contracts in pyproject.toml),
modules and functions stay small, default paths have one place, squares one finder."""

from __future__ import annotations

import ast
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


MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 80


def test_modules_stay_small() -> None:
    """One concept per file: no module of the package over 400 lines."""
    big = {
        str(p.relative_to(ROOT)): n
        for p in sorted((ROOT / "picker").rglob("*.py"))
        if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert not big, f"modules over {MAX_MODULE_LINES} lines: {big}"


def long_functions(source: str, limit: int = MAX_FUNCTION_LINES) -> dict[str, int]:
    """Functions and methods (nested ones too) longer than ``limit`` lines, from the
    ``def`` line (decorators not counted) to the last line, docstring included."""
    out = {}
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            n = node.end_lineno - node.lineno + 1  # type: ignore[operator]
            if n > limit:
                out[f"{node.name}:{node.lineno}"] = n
    return out


def test_long_functions_are_measured() -> None:
    body = "\n".join(f"    x{i} = {i}" for i in range(80))
    assert long_functions(f"def f():\n{body}\n") == {"f:1": 81}
    assert long_functions(f"def f():\n{body}\n", limit=81) == {}
    method = "class C:\n    @property\n    def m(self):\n" + body.replace("    ", "        ")
    assert long_functions(method + "\n") == {"m:3": 81}


def test_functions_stay_short() -> None:
    """One job per function: none in the package over 80 lines."""
    long = {
        f"{p.relative_to(ROOT)}:{name}": n
        for p in sorted((ROOT / "picker").rglob("*.py"))
        for name, n in long_functions(p.read_text()).items()
    }
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {long}"


DEFAULT_PATH_NAMES = {
    "default.toml",
    "sim/default.toml",
    "sim_camera.yaml",
    "calibration/sim_camera.yaml",
}


def _code_strings(tree: ast.AST) -> list[ast.Constant]:
    """String constants in code, docstrings left out."""
    docs = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    return [
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs
    ]


def test_default_paths_have_one_place() -> None:
    """The default scene and the sim camera's file are named once, in picker.paths
    (``default_scene_path``, ``sim_camera_path``); every caller asks there."""
    found = [
        f"{p.relative_to(ROOT)}:{n.lineno} {n.value!r}"
        for p in sorted((ROOT / "picker").rglob("*.py"))
        if p != ROOT / "picker" / "paths.py"
        for n in _code_strings(ast.parse(p.read_text()))
        if n.value in DEFAULT_PATH_NAMES
    ]
    assert not found, "default paths named outside picker/paths.py:\n" + "\n".join(found)


def test_squares_are_found_one_way() -> None:
    """Outside picker.fiducials squares are found only by find_squares (one undistortion
    policy): nothing else groups blobs into squares itself."""
    calls = [
        f"{p.relative_to(ROOT)}:{n.lineno}"
        for p in sorted((ROOT / "picker").rglob("*.py"))
        if "fiducials" not in p.relative_to(ROOT / "picker").parts
        for n in ast.walk(ast.parse(p.read_text()))
        if isinstance(n, ast.Call)
        and getattr(n.func, "id", getattr(n.func, "attr", None)) == "group_squares"
    ]
    assert not calls, f"group_squares called outside picker.fiducials: {calls}"
