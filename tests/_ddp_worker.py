"""Run under ``torchrun`` by tests/test_ddp.py: ``picker detector train ARGS...`` with every
file write of the detection package logged to ``LOG_DIR/rank{RANK}.txt`` (path per line),
so the test sees which rank wrote what."""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path

import torch

MODULES = ("card", "train", "train_classifier", "pretrain", "stages", "recipe")


def _logged(write, log: Path):
    def wrapper(path, *args, **kwargs):
        with log.open("a") as f:
            f.write(f"{path}\n")
        return write(path, *args, **kwargs)

    return wrapper


def main() -> int:
    torch.set_num_threads(1)
    log_dir, args = Path(sys.argv[1]), sys.argv[2:]
    log = log_dir / f"rank{os.environ['RANK']}.txt"
    log.touch()
    for name in MODULES:
        mod = importlib.import_module(f"picker.detection.{name}")
        for fn in ("atomic_write_bytes", "atomic_write_text"):
            if hasattr(mod, fn):
                setattr(mod, fn, _logged(getattr(mod, fn), log))
    from picker.cli import main as picker_main

    return picker_main(args)


if __name__ == "__main__":
    sys.exit(main())
