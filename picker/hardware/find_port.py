"""Which serial port is the arm's: the one that goes away when its USB adapter is unplugged.

As LeRobot's ``find-port``: the ports are listed, the person unplugs the arm's adapter (and
nothing else), the ports are listed again; exactly one gone is the arm's. None gone (the
adapter was not plugged in, or something else was unplugged) or several gone (a hub, or
two cables) is an error that says what to do. The person then plugs it back in; the port
it comes back as is the answer (a Linux adapter replugged while its old device is still
held open can come back as the next ``ttyUSB``).

The listing (:func:`usb_serial_ports`, ``serial.tools.list_ports``) and the prompt are
arguments: they are the hardware boundary, so tests feed sequences of listings.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from serial.tools import list_ports

from picker.errors import PickerError

__all__ = ["FindPortError", "find_port", "usb_serial_ports"]


class FindPortError(PickerError):
    """The unplug-and-replug difference did not name one port (the message says why)."""


def usb_serial_ports() -> list[str]:
    """The serial ports ``serial.tools.list_ports`` sees now (USB adapters, UARTs).

    Pseudo-terminals are left out: they come and go with other programs, never with a
    USB cable.
    """
    return sorted(p.device for p in list_ports.comports())


def find_port(
    listing: Callable[[], Iterable[str]] | None = None,
    ask: Callable[[str], object] | None = None,
    say: Callable[[str], None] = print,
) -> str:
    """Find the arm's port by unplugging its USB adapter and plugging it back in.

    Args:
        listing: the serial ports present now (called before the unplug, after it, and
            after the replug; default :func:`usb_serial_ports`).
        ask: shows a prompt and waits for the person (default ``input``: Enter).
        say: one progress line.

    Returns:
        The arm's port, as it is after the replug.

    Raises:
        FindPortError: no port went away, several did, or the port did not come back.
    """
    listing = listing or usb_serial_ports  # looked up now: a test may replace it
    ask = ask or input
    before = list(listing())
    if not before:
        raise FindPortError(
            "no serial ports found: plug the arm's USB adapter in (and power the arm), "
            "then run find-port again"
        )
    say(f"serial ports now: {', '.join(before)}")
    ask("unplug the arm's USB adapter (only that cable), then press Enter ")
    unplugged = set(listing())
    gone = [p for p in before if p not in unplugged]
    if not gone:
        raise FindPortError(
            f"no port went away when the adapter was unplugged (ports before and after: "
            f"{', '.join(before)}): was the arm's adapter plugged in when find-port started? "
            "Plug it in, wait a few seconds, then run find-port again"
        )
    if len(gone) > 1:
        raise FindPortError(
            f"{len(gone)} ports went away: {', '.join(gone)}: unplug only the arm's USB "
            "adapter (not a hub), plug the rest back in, then run find-port again"
        )
    say(f"the arm's adapter was {gone[0]}")
    ask("plug the arm's USB adapter back in, wait a few seconds, then press Enter ")
    replugged = list(listing())
    if gone[0] in replugged:
        return gone[0]
    new = [p for p in replugged if p not in unplugged]
    if len(new) == 1:
        say(f"it came back as {new[0]}")
        return new[0]
    raise FindPortError(
        f"{gone[0]} did not come back after the replug (ports now: "
        f"{', '.join(replugged) or 'none'}): plug it in firmly and run find-port again"
    )
