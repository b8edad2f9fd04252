"""Rendering in worker processes that a stop can always end: one process per worker, each
with its own share of the jobs and its own pipe back.

Why not :class:`multiprocessing.pool.Pool`: its workers share one task queue and one result
queue, each guarded by a lock. A worker killed while it holds one (a SIGTERM to the whole
process group, as systemd sends, reaches the workers too) leaves it held, and
``Pool.terminate`` then waits on it for ever. Here no lock is shared: a worker writes only
its own pipe, the parent reads them all, and a stop kills the workers outright.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

from picker.errors import PickerError


class WorkerError(PickerError):
    """A worker process failed (its error) or died (its exit code)."""


def _work(
    conn: Connection, init: Callable[..., None], init_args: tuple, fn: Callable, jobs: list
) -> None:
    """A worker: ``init(*init_args)`` once, then ``fn`` on each job, every result sent."""
    try:
        init(*init_args)
        for job in jobs:
            conn.send(("result", fn(job)))
        conn.send(("done", None))
    except Exception as e:  # the parent raises it, naming the job's worker
        conn.send(("error", f"{type(e).__name__}: {e}"))
    finally:
        conn.close()


class Workers:
    """``fn`` over ``jobs`` in ``n`` spawned processes, job k in worker k mod n.

    Ctrl-C is blocked while they start and ignored after if ``init`` ignores it (the
    mask is inherited), so it is the parent's alone. Use as a context manager: leaving it
    by an exception kills the workers at once; leaving it normally waits for them.

    Used as ``with Workers(2, init, init_args, render_one, jobs) as w: for r in
    w.results(): ...`` (see :func:`picker.detection.make_dataset.render_dataset`).
    """

    def __init__(
        self, n: int, init: Callable[..., None], init_args: tuple, fn: Callable, jobs: Sequence
    ) -> None:
        ctx = mp.get_context("spawn")
        self._procs: list[Any] = []
        self._conns: list[Connection] = []
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            for k in range(n):
                recv, send = ctx.Pipe(duplex=False)
                share = list(jobs[k::n])
                p = ctx.Process(target=_work, args=(send, init, init_args, fn, share), daemon=True)
                p.start()
                send.close()  # the worker's end: EOF here when it exits
                self._procs.append(p)
                self._conns.append(recv)
        except BaseException:
            self.stop()
            raise
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)

    def results(self) -> Iterator[Any]:
        """Each job's result as it arrives, in no fixed order.

        Raises:
            WorkerError: a worker's job raised, or a worker died before it was done.
        """
        live = {c: k for k, c in enumerate(self._conns)}
        while live:
            for c in wait(list(live)):
                k = live[c]
                try:
                    kind, value = c.recv()  # type: ignore[union-attr]
                except EOFError:
                    self._procs[k].join(1.0)
                    code = self._procs[k].exitcode
                    raise WorkerError(
                        f"render worker {k} (pid {self._procs[k].pid}) died before its "
                        f"jobs were done (exit code {code})"
                    ) from None
                if kind == "result":
                    yield value
                elif kind == "done":
                    del live[c]
                else:
                    raise WorkerError(f"render worker {k}: {value}")

    def stop(self) -> None:
        """Kill every worker now (SIGKILL: no traceback, no more writes) and reap them."""
        for p in self._procs:
            if p.is_alive():
                p.kill()
        for p in self._procs:
            p.join()
        for c in self._conns:
            c.close()

    def alive(self) -> int:
        """How many workers are still running."""
        return sum(p.is_alive() for p in self._procs)

    def join(self) -> None:
        """Wait for the workers to exit, once :meth:`results` is spent."""
        for p in self._procs:
            p.join()
        for c in self._conns:
            c.close()

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.stop() if exc_type is not None else self.join()
