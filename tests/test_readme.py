"""The README's state diagram is the transition table's (picker/task/states.py ``graph``).

To regenerate the block after changing the table: ``picker run --graph states.mmd`` and
paste the file between the README's ```mermaid fences (or run this file with
``PICKER_WRITE_README=1``, which rewrites the block in place).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from picker.fileio import atomic_write_text
from picker.task.states import graph

README = Path(__file__).resolve().parent.parent / "README.md"
BLOCK = re.compile(r"```mermaid\n(stateDiagram-v2\n.*?)```\n", re.S)


def state_block(text: str) -> str:
    """The one mermaid state diagram in ``text`` (AssertionError if not exactly one)."""
    found = BLOCK.findall(text)
    assert len(found) == 1, f"expected one ```mermaid stateDiagram-v2 block, found {len(found)}"
    return found[0]


def test_readme_state_diagram_is_the_table() -> None:
    text = README.read_text()
    expected = graph("mermaid")
    if os.environ.get("PICKER_WRITE_README") == "1" and state_block(text) != expected:
        text = BLOCK.sub(lambda m: f"```mermaid\n{expected}```\n", text)
        atomic_write_text(README, text)
    assert state_block(text) == expected, (
        "README.md's state diagram differs from picker.task.states.graph('mermaid'); "
        "regenerate it (see this file's docstring)"
    )


def test_a_changed_edge_is_caught() -> None:
    """The comparison sees one edge changed, one added or the note edited."""
    text = README.read_text()
    block = state_block(text)
    expected = graph("mermaid")
    edge = next(line for line in block.splitlines() if " --> " in line and ": " in line)
    for edit in (
        block.replace(edge, edge + " (renamed)"),
        block.replace(edge, f"{edge}\n    DONE --> HOME: again"),
        block.replace("note right of FAULT: ", "note right of FAULT: x "),
    ):
        assert edit != block
        assert state_block(text.replace(block, edit)) != expected
