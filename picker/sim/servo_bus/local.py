"""The emulated bus in-process: a pyserial port (``emu://N``) that calls the emulator directly.

For tests that must not depend on thread scheduling: writing an instruction runs
:meth:`ServoBusEmulator.process` at once, in the writer's thread, and the status packets
arrive on the emulator's clock as a wire would deliver them: the instruction's bytes, each
answer's return delay and its bytes at the port's baud rate (10 bits a byte). A host reading
before an answer is due waits for it on that clock (a stepped clock is advanced: the host
spends that time waiting for the line). A dropped answer never arrives, and the host times
out as on a real bus.

The port is pyserial's URL mechanism (``serial.serial_for_url("emu://3")``, handler module
:mod:`picker.sim.servo_bus.protocol_emu`), so the SDK's port handler, which the driver's
:class:`~picker.hardware.ports.LatencyPortHandler` opens by URL, needs no change.
"""

from __future__ import annotations

import itertools
import threading
from collections import deque
from typing import TYPE_CHECKING, Any

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException

if TYPE_CHECKING:
    from picker.sim.servo_bus.emulator import ServoBusEmulator

SCHEME = "emu"
_PACKAGE = "picker.sim.servo_bus"
if _PACKAGE not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append(_PACKAGE)

_registry: dict[str, LocalLink] = {}
_numbers = itertools.count(1)
_registry_lock = threading.Lock()


class LocalLink:
    """Registers an emulator under an ``emu://N`` URL while it is started."""

    def __init__(self, emulator: ServoBusEmulator) -> None:
        self.emulator = emulator
        self.port = f"{SCHEME}://{next(_numbers)}"
        #: Counts the starts: a port opened before a stop stays dead after a restart, as a
        #: file descriptor of an unplugged adapter does.
        self.generation = 0
        self._serving = False

    @property
    def serving(self) -> bool:
        return self._serving

    def start(self) -> None:
        with _registry_lock:
            if self._serving:
                return
            self.generation += 1
            _registry[self.port] = self
        self._serving = True

    def stop(self) -> None:
        with _registry_lock:
            _registry.pop(self.port, None)
        self._serving = False

    def drop(self) -> None:
        """The port vanishes (an unplugged adapter): open ports fail from now on."""
        self.stop()

    def restore(self) -> None:
        """The port is back at the same URL, for new opens."""
        self.start()


class LocalSerial(SerialBase):
    """A pyserial port onto an emulator started with ``transport="local"``."""

    is_open: bool  # pyserial's, typed here

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._emu: ServoBusEmulator | None = None
        self._link: LocalLink | None = None
        self._generation = 0
        self._rx = bytearray()
        self._wire: deque[tuple[float, bytes]] = deque()  # (arrival time, packet)
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self.is_open:
            raise SerialException("port is already open")
        with _registry_lock:
            link = _registry.get(str(self.port))
        if link is None:
            raise SerialException(f"{self.port}: no emulated bus is serving there")
        self._link, self._generation, self._emu = link, link.generation, link.emulator
        self._rx.clear()
        self._wire.clear()
        self.is_open = True

    def close(self) -> None:
        self.is_open = False
        self._emu = None

    def _reconfigure_port(self) -> None:
        pass  # nothing to configure: the baud rate only sets the wire time

    def _bus(self) -> ServoBusEmulator:
        if not self.is_open or self._emu is None or self._link is None:
            raise PortNotOpenError()
        if not self._link.serving or self._link.generation != self._generation:
            # An OSError, as a vanished device gives (errno EIO).
            raise SerialException(5, f"{self.port}: the emulated bus went away")
        return self._emu

    def _byte_s(self) -> float:
        return 10.0 / float(self.baudrate)

    def _arrive(self, *, wait: bool) -> None:
        """Move the packets that have arrived into the input buffer; with ``wait`` and
        nothing arrived yet, wait on the clock for the next one."""
        clock = self._bus().clock
        if wait and not self._rx and self._wire:
            due = self._wire[0][0]
            now = clock.now()
            if due > now:
                clock.sleep(due - now)
        now = clock.now()
        while self._wire and self._wire[0][0] <= now:
            self._rx += self._wire.popleft()[1]

    @property
    def in_waiting(self) -> int:
        self._arrive(wait=False)
        return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        self._arrive(wait=True)
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    def write(self, data: bytes | bytearray | memoryview) -> int:
        emu = self._bus()
        data = bytes(data)
        replies = emu.process(data)
        # The answers start once the instruction is on the line, one after the other.
        t = max(emu.clock.now(), self._wire[-1][0] if self._wire else 0.0)
        t += len(data) * self._byte_s()
        for delay, raw in replies:
            t += delay + len(raw) * self._byte_s()
            self._wire.append((t, raw))
            emu.stats["answered"] += 1
        return len(data)

    def reset_input_buffer(self) -> None:
        self._arrive(wait=False)
        self._rx.clear()

    def reset_output_buffer(self) -> None:
        pass

    def flush(self) -> None:
        pass
