"""picker.detection.workers.Workers: every job's result once, a failing or dying worker
named, and a stop that ends at once even when a worker died holding its pipe (the
multiprocessing.Pool it replaced could wait for ever on a lock a killed worker held)."""

from __future__ import annotations

import os
import signal
import time

import pytest

from picker.detection.workers import WorkerError, Workers

_FACTOR = 1


def _init(factor: int) -> None:
    global _FACTOR
    _FACTOR = factor


def _square(x: int) -> tuple[int, int]:
    return x, _FACTOR * x * x


def _fails_on_7(x: int) -> int:
    if x == 7:
        raise ValueError("job 7 is bad")
    return x


def _slow(x: int) -> tuple[int, int]:
    time.sleep(0.05)
    return x, os.getpid()


def test_every_job_is_done_once_with_the_init_applied() -> None:
    with Workers(3, _init, (2,), _square, list(range(20))) as w:
        got = dict(w.results())
    assert got == {x: 2 * x * x for x in range(20)}


def test_a_job_that_raises_is_named() -> None:
    bad = pytest.raises(WorkerError, match=r"render worker 1: ValueError: job 7 is bad")
    with bad, Workers(2, _init, (1,), _fails_on_7, list(range(10))) as w:
        list(w.results())


def test_a_killed_worker_is_named_and_the_stop_is_immediate() -> None:
    w = Workers(2, _init, (1,), _slow, list(range(400)))
    pids: set[int] = set()
    died = pytest.raises(WorkerError, match=r"died before its jobs were done \(exit code -15\)")
    with died, w:
        for _, pid in w.results():
            pids.add(pid)
            if len(pids) == 2:  # both working: kill one mid-run, as a group SIGTERM does
                os.kill(min(pids), signal.SIGTERM)
                pids.add(-1)
    t0 = time.monotonic()
    w.stop()  # again, after the context's stop: harmless
    assert time.monotonic() - t0 < 2.0
    assert w.alive() == 0
