"""One emulated Dynamixel servo: its control table as bytes, as the firmware keeps it.

Registers, alarms, boot and reset, and the protocol-level access the bus dispatch uses
(READ / WRITE with the firmware's checks, REG_WRITE + ACTION, CLEAR); the motion model
behind the present_* registers is :mod:`picker.sim.servo_bus.motion`.
"""

from __future__ import annotations

import math
import threading

from picker.dynamixel.control_table import (
    ALARM_BITS_P1,
    ALERT_BIT_P2,
    HARDWARE_ERROR_BITS_P2,
    ControlTable,
    Register,
    control_table,
)
from picker.errors import PickerError
from picker.sim.servo_bus.motion import AMBIENT_C, Obstacle, ServoMotion


class ServoBusEmulatorError(PickerError):
    """The emulator could not be set up (bad servo list, link path in the way)."""


DEFAULT_FIRMWARE = 41

# Result codes of one instruction, mapped per protocol to the status error byte.
_P1_RESULT_BITS = {
    "range": 0x08,
    "access": 0x08,
    "data_length": 0x08,
    "data_limit": 0x08,
    "angle_limit": 0x02,
    "instruction": 0x40,
    "result_fail": 0x08,
}
_P2_RESULT_CODES = {
    "result_fail": 0x01,
    "instruction": 0x02,
    "crc": 0x03,
    "range": 0x04,
    "data_length": 0x05,
    "data_limit": 0x06,
    "angle_limit": 0x06,
    "access": 0x07,
}
_P1_ALARMS = {v: k for k, v in ALARM_BITS_P1.items()}
_P2_ALARMS = {v: k for k, v in HARDWARE_ERROR_BITS_P2.items()}
# Conditions (not instruction results) that a P1 servo reports in every status packet.
_P1_CONDITIONS = ("input_voltage", "angle_limit", "overheating", "overload")


class EmulatedServo(ServoMotion):
    """One Dynamixel servo: its control table as bytes, and a motion model behind it.

    Args:
        servo_id: bus ID (0..252).
        model: model name with a control table (``"MX-28"``, ``"MX-28(2.0)"``, ...).
        present_ticks: initial present position (and goal position, as after power-up).
        firmware: firmware version reported at address 2 (P1) / 6 (P2).
        registers: initial register values by name, written as the firmware would
            (no access checks), e.g. ``{"return_delay_time": 0}``.

    Attributes:
        silent: answer nothing and apply nothing, as a servo whose cable is unplugged.
        external_load: signed fraction of max torque the world puts on the horn (gravity,
            a held block), added to the load the motion itself causes.
        obstacle: where the horn is blocked, asked every motion step (see
            :data:`~picker.sim.servo_bus.motion.Obstacle`); None: nothing in its way.
        travel: the joint's hard stops ``(low, high)`` in ticks, where the horn stalls
            whatever the goal (a truth file's range ends); None: no stops.
        lock: guards the memory; the bus shares one lock among all its servos.
    """

    def __init__(
        self,
        servo_id: int,
        model: str,
        *,
        present_ticks: int = 2048,
        firmware: int = DEFAULT_FIRMWARE,
        registers: dict[str, int] | None = None,
    ) -> None:
        if not 0 <= servo_id <= 252:
            raise ServoBusEmulatorError(f"servo ID {servo_id} outside 0..252")
        self.model = model
        self.table: ControlTable = control_table(model)
        self.protocol: float = self.table.protocol
        self.memory = bytearray(self.table.size)
        self.silent = False
        self.external_load = 0.0
        self.obstacle: Obstacle | None = None
        self.travel: tuple[float, float] | None = None
        self.lock: threading.RLock = threading.RLock()
        self._firmware = firmware
        self._alarms: set[str] = set()
        self._pending: tuple[int, bytes] | None = None  # REG_WRITE (addr, data)
        self._pos = float(present_ticks)
        self._ref = self._pos
        self._ref_v = 0.0
        self._vel = 0.0  # ticks/s
        self._load = 0.0  # fraction of max torque
        self._temp = AMBIENT_C
        self._voltage = 12.0
        self._elapsed = 0.0
        self._power_on(keep_eeprom=False)
        self._raw_write("id", servo_id)
        for name, value in (registers or {}).items():
            self.write(name, value)

    # ----------------------------------------------------------------- registers by name

    @property
    def id(self) -> int:
        return self.memory[self.table["id"].addr]

    def read(self, name: str) -> int:
        """A register's value by name (e.g. ``read("present_position")``)."""
        r = self.table[name]
        with self.lock:
            return r.decode(self.memory[r.addr : r.end])

    def write(self, name: str, value: int) -> None:
        """Set a register by name as the firmware would: no access or torque checks.

        Writing a present_* register also sets the state the motion model starts from
        (position, temperature, voltage), so the value sticks.
        """
        with self.lock:
            self._raw_write(name, value)
            if name == "present_position":
                self._pos = float(self.read(name))
                self.hold()
            elif name == "present_temperature":
                self._temp = float(value)
            elif name in ("present_voltage", "present_input_voltage"):
                self._voltage = value / 10.0

    def _raw_write(self, name: str, value: int) -> None:
        r = self.table.registers.get(name) or self.table[name]  # the KeyError names the model
        self.memory[r.addr : r.addr + r.size] = r.encode(value)

    def register_value(self, name: str, default: int = 0) -> int:
        """A register's value by name, or ``default`` where this model has no such register
        (:meth:`read` raises instead). No locking: the bus dispatch and the motion step,
        its callers, already hold the bus's lock."""
        r = self.table.registers.get(name)  # one lookup: the motion model reads every step
        if r is None:
            return default
        return int.from_bytes(self.memory[r.addr : r.addr + r.size], "little", signed=r.signed)

    # ----------------------------------------------------------------- alarms

    @property
    def alarm_names(self) -> tuple[str, ...]:
        """The alarms this servo's protocol can report."""
        return _P1_CONDITIONS if self.protocol < 2 else tuple(_P2_ALARMS)

    @property
    def alarms(self) -> frozenset[str]:
        """Active alarm names (P1 conditions / P2 hardware errors)."""
        return frozenset(self._alarms)

    def inject_alarm(self, name: str) -> None:
        """Raise an alarm as the servo's own protection would.

        P1: the alarm's bit shows in every status packet's error byte. P2: the bit is set
        in Hardware Error Status and the status packets carry the alert bit (0x80). Either
        way torque goes off if the Shutdown register selects that alarm.

        Args:
            name: ``"overload"``, ``"overheating"``, ``"input_voltage"``, plus
                ``"angle_limit"`` (P1) or ``"encoder"``, ``"electrical_shock"`` (P2).
        """
        if name not in self.alarm_names:
            raise ValueError(
                f"servo {self.id} ({self.model}): no alarm {name!r} on protocol "
                f"{self.protocol}; known: {', '.join(self.alarm_names)}"
            )
        with self.lock:
            self._alarms.add(name)
            self._update_alarm_registers()

    def clear_alarm(self, name: str | None = None) -> None:
        """Clear one alarm (or all): the condition went away. P2 Hardware Error Status stays
        latched until REBOOT, as on the real servo."""
        with self.lock:
            if name is None:
                self._alarms.clear()
            else:
                self._alarms.discard(name)
            if self.protocol < 2:
                self._update_alarm_registers()

    def _alarm_bits(self) -> int:
        bits = _P1_ALARMS if self.protocol < 2 else _P2_ALARMS
        return sum(1 << bits[a] for a in self._alarms)

    def _shutdown_active(self) -> bool:
        if self.protocol < 2:
            return bool(self._alarm_bits() & self.register_value("shutdown"))
        return bool(self.register_value("hardware_error_status") & self.register_value("shutdown"))

    def _update_alarm_registers(self) -> None:
        if self.protocol >= 2:
            latched = self.register_value("hardware_error_status") | self._alarm_bits()
            self._raw_write("hardware_error_status", latched)
        if self._shutdown_active():
            self._raw_write("torque_enable", 0)
            self.hold()

    def status_error(self, result: str | None = None) -> int:
        """The status packet's error byte for an instruction that ended with ``result``."""
        if self.protocol < 2:
            return self._alarm_bits() | (_P1_RESULT_BITS[result] if result else 0)
        alert = ALERT_BIT_P2 if self.register_value("hardware_error_status") else 0
        return alert | (_P2_RESULT_CODES[result] if result else 0)

    # ----------------------------------------------------------------- boot, reset

    def _power_on(self, *, keep_eeprom: bool) -> None:
        """RAM back to its initial values (EEPROM too unless kept), goal = present."""
        eeprom_end = self.table.eeprom_end
        old = bytes(self.memory)
        for r in self.table.registers.values():
            if keep_eeprom and r.area == "EEPROM":
                continue
            self.memory[r.addr : r.end] = r.encode(r.init or 0)
        if keep_eeprom:
            self.memory[:eeprom_end] = old[:eeprom_end]
        self._raw_write("firmware_version", self._firmware)
        self._alarms.clear()
        self._pending = None
        self.hold()
        if self.table.has("torque_limit"):
            self._raw_write("torque_limit", self.register_value("max_torque", 1023))
        self._raw_write("goal_position", round(self._pos))
        self._publish()

    def reboot(self) -> None:
        """REBOOT: RAM to initial values, torque off, alarms cleared, EEPROM kept."""
        with self.lock:
            self._power_on(keep_eeprom=True)

    def factory_reset(self, option: int = 0xFF) -> None:
        """FACTORY_RESET: everything to factory values; P2 ``option`` 0x01 keeps the ID,
        0x02 keeps ID and baud rate (P1 resets everything, ID becomes 1)."""
        with self.lock:
            sid, baud = self.id, self.register_value("baud_rate")
            self._power_on(keep_eeprom=False)
            if self.protocol >= 2 and option in (0x01, 0x02):
                self._raw_write("id", sid)
            if self.protocol >= 2 and option == 0x02:
                self._raw_write("baud_rate", baud)

    # ----------------------------------------------------------------- protocol-level access

    def read_bytes(self, addr: int, length: int) -> tuple[str | None, bytes]:
        """READ as the bus does it: ``(result, data)``; reserved gaps read as 0."""
        if length < 1 or addr + length > len(self.memory):
            return "access", b""
        return None, bytes(self.memory[addr : addr + length])

    def check_write(self, addr: int, data: bytes) -> str | None:
        """The result a WRITE of ``data`` at ``addr`` would get, without applying it."""
        end = addr + len(data)
        if not data or end > len(self.memory):
            return "access"
        touched: list[Register] = []
        a = addr
        while a < end:
            r = self.table.containing(a)
            if r is None:
                return "access"
            if self.protocol >= 2 and (r.addr < addr or r.end > end):
                return "data_length"
            touched.append(r)
            a = r.end
        new = bytearray(self.memory)
        new[addr:end] = data
        torque_on = self.register_value("torque_enable") == 1
        for r in touched:
            if not r.writable:
                return "access"
            if self.protocol >= 2 and r.area == "EEPROM" and torque_on:
                return "access"  # the EEPROM area is locked while torque is on
            value = r.decode(new[r.addr : r.end])
            result = self._check_value(r, value, new)
            if result:
                return result
        return None

    def _check_value(self, r: Register, value: int, new: bytearray) -> str | None:
        def at(name: str) -> int:
            reg = self.table[name]
            return reg.decode(new[reg.addr : reg.end])

        if r.name == "torque_enable" and value > 1:
            return "range"
        if r.name == "status_return_level" and value > 2:
            return "range"
        if r.name == "id" and value > 252:
            return "range"
        if r.name == "goal_position":
            if self.protocol < 2:
                cw, ccw = at("cw_angle_limit"), at("ccw_angle_limit")
                joint_mode = (cw, ccw) not in ((0, 0), (4095, 4095))
                if joint_mode and not cw <= value <= ccw:
                    return "angle_limit"
            elif at("operating_mode") == 3 and not (
                at("min_position_limit") <= value <= at("max_position_limit")
            ):
                return "data_limit"
        if r.name == "profile_velocity" and self.protocol >= 2 and value > at("velocity_limit"):
            return "data_limit"
        return None

    def apply_write(self, addr: int, data: bytes) -> None:
        """Store ``data`` (already checked) and react as the firmware does."""
        torque_addr = self.table["torque_enable"].addr
        was_on = self.memory[torque_addr] == 1
        self.memory[addr : addr + len(data)] = data
        if addr <= torque_addr < addr + len(data):
            if self.memory[torque_addr] == 1 and self._shutdown_active():
                self.memory[torque_addr] = 0  # cannot re-enable while the alarm holds
            if was_on and self.memory[torque_addr] == 0:
                self.hold()
        self._publish()  # the moving flag etc. follow at once, not at the next motion step

    def register_write(self, addr: int, data: bytes) -> None:
        """REG_WRITE: keep the write until ACTION."""
        self._pending = (addr, bytes(data))
        self._set_registered(1)

    def action(self) -> bool:
        """ACTION: apply the registered write; False if there was none."""
        if self._pending is None:
            return False
        addr, data = self._pending
        self._pending = None
        self._set_registered(0)
        if self.check_write(addr, data) is None:
            self.apply_write(addr, data)
        return True

    def _set_registered(self, flag: int) -> None:
        name = "registered" if self.table.has("registered") else "registered_instruction"
        self._raw_write(name, flag)

    def clear_multi_turn(self) -> str | None:
        """CLEAR (P2, option 0x01): present position back into one turn; fails while moving."""
        if self.register_value("moving"):
            return "result_fail"
        self._pos = math.fmod(self._pos, self.table.resolution)
        if self._pos < 0:
            self._pos += self.table.resolution
        self.hold()
        self._publish()
        return None

    def __repr__(self) -> str:
        return f"EmulatedServo(id={self.id}, model={self.model!r}, pos={self._pos:.1f})"
