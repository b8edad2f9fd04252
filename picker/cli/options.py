"""Shared argparse types for numeric options, and output files checked before work starts.

Each type rejects what its option cannot mean (NaN, infinity, a negative count, a
probability above 1), so a bad value is a usage error (exit code 2) that names the option,
before any work or device access starts, and no command re-checks it.

>>> non_negative_float("0.3")
0.3
>>> non_negative_float("nan")
Traceback (most recent call last):
    ...
argparse.ArgumentTypeError: expected a finite number, got 'nan'
>>> int_range(0, 254)("300")
Traceback (most recent call last):
    ...
argparse.ArgumentTypeError: expected an integer in 0..254, got '300'
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = [
    "finite_float",
    "float_range",
    "int_range",
    "non_negative_float",
    "non_negative_int",
    "positive_float",
    "positive_int",
    "probability",
    "seed",
]

#: numpy's generators take any non-negative integer; 2**63 keeps seeds printable as JSON ints.
_SEED_MAX = 2**63 - 1


def _int(text: str, what: str) -> int:
    try:
        return int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None


def finite_float(text: str) -> float:
    """A finite number (not NaN, not infinite)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def float_range(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> Callable[[str], float]:
    """A type for a finite number within ``[lo, hi]`` (``lo_open``/``hi_open``: exclusive).

    >>> float_range(0, 1)("0.5")
    0.5
    """
    a = "(" if lo_open else "["
    b = ")" if hi_open else "]"
    if lo is not None and hi is not None:
        what = f"a number in {a}{lo:g}, {hi:g}{b}"
    elif lo is not None:
        what = f"a number {'>' if lo_open else '>='} {lo:g}"
    elif hi is not None:
        what = f"a number {'<' if hi_open else '<='} {hi:g}"
    else:
        what = "a finite number"

    def parse(text: str) -> float:
        v = finite_float(text)
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        if hi is not None and (v >= hi if hi_open else v > hi):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v

    parse.__name__ = "number"  # argparse names the type in "invalid <name> value"
    return parse


def int_range(
    lo: int | None = None, hi: int | None = None, *, what: str | None = None
) -> Callable[[str], int]:
    """A type for an integer within ``lo..hi`` (inclusive; None: unbounded).

    ``what`` replaces the generated description in messages ("an integer in 0..254").
    """
    if what is not None:
        pass
    elif lo is not None and hi is not None:
        what = f"an integer in {lo}..{hi}"
    elif lo is not None:
        what = "a positive integer" if lo == 1 else f"an integer >= {lo}"
    elif hi is not None:
        what = f"an integer <= {hi}"
    else:
        what = "an integer"

    def parse(text: str) -> int:
        v = _int(text, what)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v

    parse.__name__ = "integer"
    return parse


non_negative_float = float_range(0)
non_negative_float.__doc__ = "A finite number >= 0."
positive_float = float_range(0, lo_open=True)
positive_float.__doc__ = "A finite number > 0."
probability = float_range(0, 1)
probability.__doc__ = "A probability in [0, 1]."
non_negative_int = int_range(0)
non_negative_int.__doc__ = "An integer >= 0."
positive_int = int_range(1)
positive_int.__doc__ = "An integer >= 1."
seed = int_range(0, _SEED_MAX, what="a seed: an integer in 0..2**63-1")
seed.__doc__ = "A random seed: an integer in 0..2**63-1."


def add_task_bench_options(p: argparse.ArgumentParser, what: str, default: int) -> None:
    """The options every whole-task bench shares (``bench pick``, ``bench soak``):
    ``--trials``/``--tasks`` (named ``what``), ``--seed``, ``--arm``, ``--hil``, ``--detector``.
    """
    p.add_argument(
        f"--{what}", type=positive_int, default=default, help="tasks (default: %(default)s)"
    )
    p.add_argument("--seed", type=seed, default=0, help="first table's seed")
    p.add_argument("--arm", help="arm description in hardware/ (default: arm4)")
    p.add_argument("--hil", action="store_true", help="through the real driver and emulated bus")
    p.add_argument("--detector", default="blocks", help="model folder, or 'truth'")
