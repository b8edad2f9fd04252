"""Serial ports for the Dynamixel bus: open one through the SDK, or say which ones exist.

A missing port is the most common first error on a real rig (wrong ``/dev/ttyUSB*``, adapter
unplugged, emulator not started), so the error lists what is there instead of a bare errno.

Besides device paths, a port may be any pyserial URL (``socket://host:port`` for a serial
server, ``rfc2217://...``, or the emulator's in-process ``emu://N``): the port handler opens
it with ``serial.serial_for_url``, which opens a plain path as ``serial.Serial`` does.
"""

from __future__ import annotations

import errno
import glob
import os
import termios
from pathlib import Path
from typing import Any

import serial
from dynamixel_sdk import PortHandler
from serial.tools import list_ports

from picker.dynamixel.packets import PING, instruction_packet
from picker.errors import PickerError
from picker.interfaces import Clock

#: What a serial port raises when the device goes away (pyserial's SerialException is an
#: OSError; its termios calls raise termios.error).
PORT_FAULTS = (OSError, termios.error)

#: The baud rates the SDK's port handler sets (``PortHandler.getCFlagBaud``).
SDK_BAUDS = (
    9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000,
    1152000, 2000000, 2500000, 3000000, 3500000, 4000000,
)  # fmt: skip

#: Longest wait of one read of the port [s] (see :meth:`LatencyPortHandler.readPort`).
READ_WAIT_S = 0.001

#: The SDK's own USB latency allowance (``dynamixel_sdk.port_handler.LATENCY_TIMER``), in ms.
SDK_LATENCY_MS = 16.0


class PortNotFoundError(PickerError):
    """The serial port does not exist; the message lists the ones that do."""

    def __init__(self, port: str, available: list[str]) -> None:
        self.port = port
        self.available = available
        listing = ", ".join(available) if available else "none found"
        super().__init__(f"serial port {port!r} does not exist; serial ports here: {listing}")


class PortOpenError(PickerError):
    """The serial port exists but could not be opened (permissions, busy, bad baud)."""


class PortBusyError(PortOpenError):
    """Another session holds the serial port (it is opened exclusively, so a second
    program cannot switch torque or send goals behind a running task's back).

    Attributes:
        port: the port's name.
        holders: ``(pid, command line)`` of the processes holding its lock, where known.
    """

    def __init__(self, port: str, holders: list[tuple[int, str]]) -> None:
        self.port = port
        self.holders = holders
        who = (
            "held by " + ", ".join(f"process {pid} ({cmd})" for pid, cmd in holders)
            if holders
            else "another process holds it"
        )
        super().__init__(
            f"serial port {port!r} is in use: {who}; stop that session first "
            "(one program at a time drives a servo bus)"
        )


def port_holders(name: str) -> list[tuple[int, str]]:
    """Processes holding an exclusive lock on device ``name``: ``(pid, command line)``.

    From ``/proc/locks`` (``FLOCK ... WRITE <pid> <major>:<minor>:<inode>``, the lock
    pyserial's ``exclusive=True`` takes); empty where there is no ``/proc``.
    """
    try:
        st = os.stat(name)
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return []
    want = (os.major(st.st_dev), os.minor(st.st_dev), st.st_ino)
    found = []
    for line in lines:
        fields = line.split()
        if len(fields) < 6 or fields[1] != "FLOCK":
            continue
        try:
            pid = int(fields[4])
            major, minor, inode = fields[5].split(":")
            key = (int(major, 16), int(minor, 16), int(inode))
        except ValueError:
            continue
        if key == want:
            try:
                raw = Path(f"/proc/{pid}/cmdline").read_bytes()
                cmd = " ".join(a.decode(errors="replace") for a in raw.split(b"\0") if a)
            except OSError:
                cmd = "?"
            found.append((pid, cmd[:80] or "?"))
    return found


def list_serial_ports() -> list[str]:
    """Serial devices that exist now: USB adapters, on-board UARTs and pseudo-terminals.

    ``serial.tools.list_ports`` finds hardware ports; pseudo-terminals (``/dev/pts/N``, what
    ``picker sim servo-bus`` opens) and symlinks to them are added because list_ports skips
    them, and on a hardware-in-the-loop rig they are exactly what the user is looking for.
    """
    found = [p.device for p in list_ports.comports()]
    for pattern in ("/dev/ttyUSB*", "/dev/ttyACM*", "/dev/serial/by-id/*"):
        found += glob.glob(pattern)
    found += sorted((p for p in glob.glob("/dev/pts/[0-9]*")), key=lambda p: int(Path(p).name))
    seen: set[str] = set()
    unique = []
    for p in found:
        if p not in seen:
            seen.add(p)
            unique.append(p)
    return unique


class LatencyPortHandler(PortHandler):
    """The SDK's PortHandler with the USB latency allowance as a setting.

    The SDK waits ``tx_time * bytes + 2 * LATENCY_TIMER + 2`` ms for a status packet, with
    ``LATENCY_TIMER = 16`` ms fixed for FTDI adapters at their default latency. A
    pseudo-terminal or an adapter set to 1 ms latency needs far less, and every dropped
    packet costs one full timeout, so the allowance is configurable here.
    """

    is_open: bool  # the SDK's attributes, typed here (the SDK has no annotations)

    def __init__(self, port_name: str, latency_ms: float = SDK_LATENCY_MS) -> None:
        super().__init__(port_name)
        self.latency_ms = float(latency_ms)
        #: The status timeout last set [ms] (kept after it expires).
        self.window_ms = 0.0

    def setupPort(self, cflag_baud: int) -> bool:  # noqa: N802 (SDK name)
        """The SDK's setupPort, opening the port by URL (a path opens as before).

        A device path is opened exclusively (``flock``, as pyserial's ``exclusive=True``):
        a second program on the same bus would send goals and torque writes the running
        one does not know of, and its status packets would be read by both.
        """
        if self.is_open:
            self.closePort()
        extra = {} if "://" in self.port_name else {"exclusive": True}
        self.ser = serial.serial_for_url(
            self.port_name,
            baudrate=self.baudrate,
            bytesize=serial.EIGHTBITS,
            timeout=READ_WAIT_S,
            **extra,
        )
        self.is_open = True
        self.ser.reset_input_buffer()
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True

    def readPort(self, length: int) -> bytes:  # noqa: N802 (SDK name)
        """Up to ``length`` bytes, waiting at most :data:`READ_WAIT_S` for them.

        The SDK polls this in a loop until a status packet is complete or its timeout
        runs out; with a zero read timeout that loop spins, holding the interpreter lock
        and a core. On a loaded host the spin starved whoever has to answer: the emulated
        bus's thread in the same process, another process on the same cores. Waiting in
        ``select`` frees both, and returns as soon as bytes arrive.
        """
        return self.ser.read(length)

    def setPacketTimeout(self, packet_length: int) -> None:  # noqa: N802 (SDK name)
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + self.latency_ms * 2.0 + 2.0
        # The SDK zeroes packet_timeout once it expires; the bus needs to know what it was.
        self.window_ms = self.packet_timeout


def open_port(name: str, baud: int, *, latency_ms: float = SDK_LATENCY_MS) -> LatencyPortHandler:
    """Open ``name`` at ``baud`` through the SDK's PortHandler (pyserial underneath).

    Raises:
        PortNotFoundError: the device does not exist (lists the ones that do).
        PortBusyError: another session holds it (names the process).
        PortOpenError: it exists but cannot be opened, or the baud rate is not supported.
    """
    is_url = "://" in name
    if not is_url and not os.path.exists(name):
        raise PortNotFoundError(name, list_serial_ports())
    port = LatencyPortHandler(name, latency_ms)
    try:
        ok = port.setBaudRate(baud)  # opens the port at this baud
    except (serial.SerialException, ValueError) as e:  # ValueError: an unknown URL scheme
        if not is_url and not os.path.exists(name):
            raise PortNotFoundError(name, list_serial_ports()) from None
        if getattr(e, "errno", None) in (errno.EAGAIN, errno.EWOULDBLOCK):
            raise PortBusyError(name, port_holders(name)) from None
        hint = " (is your user in the 'dialout' group?)" if "ermission" in str(e) else ""
        raise PortOpenError(f"cannot open serial port {name!r}: {e}{hint}") from None
    if not ok:
        raise PortOpenError(
            f"serial port {name!r}: baud rate {baud} not supported by the SDK (it sets "
            f"{', '.join(map(str, SDK_BAUDS))}; an MX-28 runs at 57600 or 1000000 by default)"
        )
    return port


def fault_reason(e: BaseException) -> str:
    """The OS's words for a port fault (``"Input/output error"``)."""
    if isinstance(e, OSError) and e.strerror:
        return e.strerror
    if isinstance(e, termios.error) and len(e.args) > 1:
        return str(e.args[1])
    return str(e) or type(e).__name__


def echoes(ser: Any, protocol: float, latency_ms: float, clock: Clock) -> bool:
    """Whether the serial line ``ser`` sends our own bytes back (a loopback, not a bus).

    Sends a PING to ID 253, which no servo map uses, and compares what comes back within
    a status timeout with what was sent: on a loopback the echo of a PING would read as a
    servo's answer, and of a READ as model number 512.
    """
    sent = instruction_packet(protocol, 253, PING)
    ser.write(sent)
    got = b""
    deadline = clock.now() + (2 * latency_ms + 10) / 1000
    while len(got) < len(sent) and clock.now() < deadline:
        got += ser.read(len(sent) - len(got))
        clock.sleep(0.0005)
    return got == sent
