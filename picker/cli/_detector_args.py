"""argparse types of the ``picker detector`` options: numbers in their ranges, finite
(``float()`` takes "nan", "inf" and "1e400"), and WxH image sizes."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def positive_int(s: str) -> int:
    v = int(s)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {s}")
    return v


def int_in(lo: int, hi: int, name: str) -> Callable[[str], int]:
    """An argparse type: an integer in [lo, hi]."""

    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {s!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"expected {lo} to {hi}, got {s}")
        return v

    parse.__name__ = name
    return parse


def float_in(lo: float, hi: float, name: str, open_lo: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number in [lo, hi] (in (lo, hi] with ``open_lo``).

    ``float()`` takes "nan", "inf" and "1e400"; NaN passes no range check by comparison,
    so finiteness is checked first.
    """

    def parse(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
        low_ok = v > lo if open_lo else v >= lo
        if not math.isfinite(v) or not low_ok or v > hi:
            span = f"{'(' if open_lo else '['}{lo:g}, {hi:g}]"
            raise argparse.ArgumentTypeError(f"expected a finite number in {span}, got {s}")
        return v

    parse.__name__ = name
    return parse


SEED = int_in(0, 2**32 - 1, "seed")  # numpy's generators take no negative seed
THREADS = int_in(1, 256, "threads")
LR = float_in(0.0, 1.0, "learning rate", open_lo=True)
BATCH = int_in(1, 4096, "batch size")  # a batch is drawn at once: 10**9 would not fit


def image_size(s: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in s.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH such as 640x480, got {s!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"expected sides of 16-4096 px, got {s!r}")
    return w, h
