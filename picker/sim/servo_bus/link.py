"""The emulated bus on a pseudo-terminal: a thread that reads instructions, writes answers.

``os.openpty`` gives a master (the emulator's end) and a slave device (``/dev/pts/N``) that
pyserial and the SDK open as they open ``/dev/ttyUSB0``. The thread reads what the host
sends, hands it to :meth:`ServoBusEmulator.process`, waits each answer's return delay and
writes it back; between packets it keeps the servos moving (:meth:`ServoBusEmulator.advance`).

A pty is a real-time line, so its waits (return delay, the inter-byte timeout that abandons
a half-received packet, a reader that stopped reading) run on the emulator's clock when
that clock is real time. When it is a stepped clock (one with ``subscribe``, whose time
only the test advances) they run on the wall clock instead: the servos' motion then follows
the stepped clock, the line's timing stays the line's.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import tty
from pathlib import Path
from typing import TYPE_CHECKING

from picker.clock import WallClock
from picker.interfaces import Clock
from picker.sim.servo_bus.motion import STEP_PERIOD_S
from picker.sim.servo_bus.servo import ServoBusEmulatorError

if TYPE_CHECKING:
    from picker.sim.servo_bus.emulator import ServoBusEmulator

#: Seconds of silence after which a half-received packet is abandoned (a servo's
#: inter-byte timeout; the SDK's own packet timeout is ~34 ms).
PACKET_IDLE_S = 0.02
#: How long a status packet waits for a reader that has stopped reading [s].
SEND_WAIT_S = 0.1


def _holders(device: str) -> list[int]:
    """Other processes that have ``device`` open (from ``/proc``; empty where there is none)."""
    pids = []
    for fd_dir in Path("/proc").glob("[0-9]*/fd"):
        pid = int(fd_dir.parent.name)
        if pid == os.getpid():
            continue
        try:
            if any(os.readlink(fd) == device for fd in fd_dir.iterdir()):
                pids.append(pid)
        except OSError:  # gone, or not ours to look at
            continue
    return sorted(pids)


def _open_pty(want: str | None = None) -> tuple[int, int]:
    """A new pseudo-terminal (master, slave), its slave in raw mode.

    With ``want`` (``/dev/pts/N``), ptys with lower numbers that come first are held and
    let go again, so the new one gets number N if it is free.
    """
    held: list[tuple[int, int]] = []
    try:
        while True:
            master, slave = os.openpty()
            name = os.ttyname(slave)
            lower = want is not None and name != want and _pts_number(name) < _pts_number(want)
            if not lower or len(held) >= 64:
                break
            held.append((master, slave))
    finally:
        for fds in held:
            for fd in fds:
                os.close(fd)
    # Raw mode on the slave: no echo, no CR/LF mapping, no ^C or ^S handling, so every
    # byte (0x03, 0x0D, 0x11, ...) passes unchanged even before a client sets the port up.
    tty.setraw(slave)
    os.set_blocking(master, False)
    return master, slave


def _pts_number(name: str) -> int:
    tail = Path(name).name
    return int(tail) if tail.isdigit() else -1


class PtyLink:
    """Serve an emulator on a new pseudo-terminal.

    Args:
        emulator: whose :meth:`~ServoBusEmulator.process` answers.
        symlink: also make a symlink at this path to the pty (removed on :meth:`stop`).

    Attributes:
        port: the pty's slave device path.
        io_clock: the clock the line's waits run on (see the module docstring).
    """

    def __init__(self, emulator: ServoBusEmulator, *, symlink: str | Path | None = None) -> None:
        self.emulator = emulator
        stepped = hasattr(emulator.clock, "subscribe")
        self.io_clock: Clock = WallClock() if stepped else emulator.clock
        self._symlink = Path(symlink) if symlink is not None else None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._master, self._slave = _open_pty()
        self.port: str = os.ttyname(self._slave)

    @property
    def serving(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Make the symlink and start the serving thread (idempotent).

        After :meth:`stop`, on a new pty: at the same device path where the kernel has
        that number free (it hands out the lowest free one; a client still holding the old
        pty open keeps its number taken), and the symlink points to it.
        """
        if self._thread is not None:
            return
        if self._master < 0:
            self._master, self._slave = _open_pty(want=self.port)
            self.port = os.ttyname(self._slave)
        if self._symlink is not None:
            if self._symlink.is_symlink() or self._symlink.exists():
                if not self._symlink.is_symlink():
                    raise ServoBusEmulatorError(
                        f"--link {self._symlink}: exists and is not a symlink"
                    )
                target = os.path.realpath(self._symlink)
                holders = _holders(target) if os.path.exists(target) else []
                if holders:
                    # Taking the name would cut the clients of a live emulator off silently.
                    raise ServoBusEmulatorError(
                        f"--link {self._symlink}: points to {target}, which process "
                        f"{', '.join(map(str, holders))} has open (a running emulator?); "
                        "stop it, or choose another --link"
                    )
                self._symlink.unlink()  # stale: its pseudo-terminal is gone
            self._symlink.symlink_to(self.port)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="servo-bus-emulator", daemon=True)
        self._thread.start()

    def drop(self) -> None:
        """The port vanishes, as an unplugged adapter's does: serving stops, the pty closes
        (its clients' reads and writes fail), the symlink goes."""
        self.stop()

    def restore(self) -> None:
        """The port comes back (:meth:`start` after :meth:`stop`)."""
        self.start()

    def stop(self) -> None:
        """Stop serving, close the pty and remove the symlink. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1
        if self._symlink is not None and self._symlink.is_symlink():
            with contextlib.suppress(OSError):
                if os.readlink(self._symlink) == self.port:
                    self._symlink.unlink()

    def _run(self) -> None:
        emu = self.emulator
        while not self._stop.is_set():
            try:
                self._serve()
            except Exception as e:  # keep serving: a stalled bus hangs the driver under test
                emu.stats["internal_errors"] += 1
                emu.last_error = e
                emu.reset_parser()

    def _serve(self) -> None:
        emu, clock = self.emulator, self.io_clock
        last_rx = clock.now()
        while not self._stop.is_set():
            r, _, _ = select.select([self._master], [], [], STEP_PERIOD_S)
            replies: list[tuple[float, bytes]] = []
            if r:
                try:
                    data = os.read(self._master, 4096)
                except (BlockingIOError, InterruptedError):
                    data = b""
                except OSError:  # EIO: no reader on the slave side; wait for one
                    clock.sleep(STEP_PERIOD_S)
                    data = b""
                if data:
                    last_rx = clock.now()
                    replies = emu.process(data)
            elif emu.pending and clock.now() - last_rx > PACKET_IDLE_S:
                replies = emu.expire()
            wait = SEND_WAIT_S
            for delay, raw in replies:
                if self._stop.is_set():
                    break
                if delay > 0:
                    clock.sleep(delay)
                # Once the reader has stalled, drop the rest of this batch at once.
                if not self._send(raw, wait):
                    wait = 0.0
            emu.advance()

    def _send(self, raw: bytes, wait: float) -> bool:
        """Write a status packet; give up (and count it) if nobody reads for ``wait`` s."""
        stats = self.emulator.stats
        view = memoryview(raw)
        deadline = self.io_clock.now() + wait
        while view:
            try:
                n = os.write(self._master, view)
                view = view[n:]
            except (BlockingIOError, InterruptedError):
                left = deadline - self.io_clock.now()
                if left <= 0 or not select.select([], [self._master], [], left)[1]:
                    stats["tx_overflow"] += len(view)
                    return False
            except OSError:
                stats["tx_overflow"] += len(view)
                return False
        stats["answered"] += 1
        return True
