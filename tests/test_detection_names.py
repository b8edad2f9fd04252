"""One name per concept in the detector package: no two classes share a name (there were
two ``CropClassifier``: the class stage and the backbone's pre-training network)."""

from __future__ import annotations

import ast
from collections import Counter
from pathlib import Path

import picker.detection

PACKAGE = Path(picker.detection.__file__).parent


def test_detector_classes_have_distinct_names() -> None:
    names = Counter(
        node.name
        for p in sorted(PACKAGE.glob("*.py"))
        for node in ast.walk(ast.parse(p.read_text()))
        if isinstance(node, ast.ClassDef)
    )
    assert not [n for n, k in names.items() if k > 1], names.most_common(3)


def test_the_pretraining_network_is_named_for_what_it_is() -> None:
    from picker.detection.classifier import CropClassifier
    from picker.detection.pretrain import BackboneClassifier

    assert BackboneClassifier is not CropClassifier
    assert BackboneClassifier(4).fc.out_features == 5  # 4 classes + background


def test_detector_functions_stay_short() -> None:
    """No function of the detector's modules (and its CLI) over 80 lines, docstring in:
    ``register``, ``evaluate``, ``train`` and ``train_classifier`` were 90-142."""
    files = sorted(PACKAGE.glob("*.py")) + [PACKAGE.parent / "cli" / "detector.py"]
    long = {
        f"{p.name}:{node.name}": node.end_lineno - node.lineno + 1  # type: ignore[operator]
        for p in files
        for node in ast.walk(ast.parse(p.read_text()))
        if isinstance(node, ast.FunctionDef) and node.end_lineno - node.lineno + 1 > 80  # type: ignore[operator]
    }
    assert not long, long
