"""The Dynamixel driver's own errors: a failed bus transaction, a bus that is not the arm.

Both name the servos by ID and joint (:func:`picker.errors.servo_label`). A bus failure is
an :class:`picker.errors.ArmFault` (the arm stops itself on one), so task code catches it
with the other backends' faults.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from picker.errors import ArmFault, PickerError, servo_label


class ServoBusError(ArmFault):
    """A bus transaction failed after its retries, or a servo rejected an instruction.

    Attributes:
        servo_ids: the servos that did not answer correctly (first one also as ``servo_id``).
        instruction: what was sent, e.g. ``"READ present_position"``, ``"BULK_READ"``.
        result: the SDK's text (``getTxRxResult`` / ``getRxPacketError``).
        retries: how many times the instruction was sent again.
    """

    def __init__(
        self,
        servo_ids: Sequence[int],
        instruction: str,
        result: str,
        retries: int,
        names: Mapping[int, str] | None = None,
    ) -> None:
        self.servo_ids = tuple(servo_ids)
        self.servo_id = self.servo_ids[0] if self.servo_ids else None
        self.instruction = instruction
        self.result = result
        self.retries = retries
        who = ", ".join(servo_label(i, names) for i in self.servo_ids) or "bus"
        super().__init__(
            f"servo {who}: {instruction} failed after {retries} "
            f"retr{'y' if retries == 1 else 'ies'}: {result}"
        )


class PortLostError(ServoBusError):
    """The serial port failed at the OS level: the adapter was unplugged, or the emulator
    behind a pseudo-terminal stopped. Every later transaction on the bus raises it again.

    Attributes:
        port: the port's name.
        reason: the OS's words (``"Input/output error"``).
    """

    def __init__(self, port: str, reason: str, instruction: str = "") -> None:
        self.port, self.reason = port, reason
        self.servo_ids, self.servo_id = (), None
        self.instruction, self.result, self.retries = instruction, reason, 0
        during = f" during {instruction}" if instruction else ""
        ArmFault.__init__(
            self,
            f"port {port} lost{during}: {reason} (adapter unplugged, or the servo-bus "
            "emulator stopped?)",
        )


class EchoingPortError(PickerError):
    """The port returns every byte sent to it: a loopback, not a servo bus.

    Without this check the echo of a PING reads as a status packet, and of a READ as a
    model number (512), so every ID seems to answer.
    """

    def __init__(self, port: str) -> None:
        self.port = port
        super().__init__(
            f"{port} echoes every byte sent to it (a loopback adapter, or TX wired to RX "
            "with no servo on the bus?): no servo answers there (nothing was moved)"
        )


class ServoSetupError(PickerError):
    """Configured servos are missing or are another model; nothing was moved.

    Attributes:
        missing: servo ID -> why (the SDK's result text).
        wrong_model: servo ID -> (model number found, model number expected).
    """

    def __init__(
        self,
        port: str,
        missing: Mapping[int, str],
        wrong_model: Mapping[int, tuple[int, int]],
        names: Mapping[int, str],
        *,
        protocol: float | None = None,
        baud: int | None = None,
    ) -> None:
        self.missing = dict(missing)
        self.wrong_model = dict(wrong_model)
        lines = []
        if self.missing:
            lines.append(
                "not answering: " + ", ".join(servo_label(i, names) for i in sorted(self.missing))
            )
        for i, (found, want) in sorted(self.wrong_model.items()):
            lines.append(f"servo {servo_label(i, names)} is model number {found}, expected {want}")
        hint = ""
        if self.missing and not self.wrong_model and len(self.missing) == len(names or missing):
            # Nobody answered: most often the wrong protocol or baud rate, not a dead bus.
            tried = f"tried protocol {protocol:.1f} at {baud} baud" if protocol else "tried"
            hint = (
                f"; {tried} (the servo map's); `picker hw scan --port {port} --protocol "
                "1.0 2.0 --baud 57600 1000000` lists what answers at other settings"
            )
        super().__init__(
            f"servo bus on {port}: " + "; ".join(lines) + hint + " (nothing was moved)"
        )
