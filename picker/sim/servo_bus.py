"""An emulated Dynamixel bus on a pseudo-terminal, for hardware-in-the-loop runs and tests.

:class:`ServoBusEmulator` opens a pty (``os.openpty``) and answers on it as the servos of a
servo map would: each :class:`EmulatedServo` holds its model's control table as bytes
(:mod:`picker.dynamixel.control_table`), follows its goal position at the profile velocity
(P2) / moving speed (P1), and reports present position, velocity, load, temperature and the
moving flag. The real driver (or the official SDK) opens :attr:`ServoBusEmulator.port` as it
would ``/dev/ttyUSB0``::

    with emulator_from_servo_map("hardware/arm4.toml") as bus:
        port = dynamixel_sdk.PortHandler(bus.port)

Faults: ``drop`` / ``corrupt`` probabilities per status packet, :attr:`EmulatedServo.silent`
(a disconnected servo), :meth:`EmulatedServo.inject_alarm` and
:meth:`ServoBusEmulator.schedule_alarm` (an alarm after N seconds).

Where the e-Manual leaves behaviour open, the emulator's choices are:

- Packets with a wrong checksum / CRC get no answer (the ID byte itself may be the corrupt
  one); the host times out and retries.
- Protocol 1.0 has no access-error code: writing a read-only or undefined address answers
  the Range Error bit (0x08); Protocol 2.0 answers Access Error (0x07).
- Protocol 1.0 accepts writes to part of a multi-byte register; Protocol 2.0 answers Data
  Length Error (0x05), as its e-Manual describes.
- Torque Enable turns on without touching Goal Position, so a host that does not write the
  present position as the goal first sees the joint jump, as on the real arm.
- After a shutdown alarm, Torque Enable writes are ignored until REBOOT (P2) or until the
  alarm clears (P1); the status packets carry the alarm meanwhile.
- A WRITE is answered under the state it leaves: the write that sets Status Return Level to
  0 or 1 gets no status, and one that changes the ID answers from the new ID.
- Indirect addresses, wheel / velocity / multi-turn operating modes, profile acceleration
  and the Lock register are not modelled (the goal is followed at constant speed).
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import select
import threading
import time
import tty
from collections.abc import Callable, Sequence
from pathlib import Path

from picker.clock import WallClock
from picker.dynamixel import packets as pk
from picker.dynamixel.control_table import (
    ALARM_BITS_P1,
    ALERT_BIT_P2,
    HARDWARE_ERROR_BITS_P2,
    ControlTable,
    Register,
    control_table,
)
from picker.dynamixel.servo_map import ServoMap, load_servo_map
from picker.errors import PickerError
from picker.interfaces import Clock

#: MX-28 no-load speed at 12 V (datasheet: 55 rpm); neither protocol's limits go faster.
NO_LOAD_RPM = 55.0
TICKS_PER_REV = 4096
AMBIENT_C = 30.0
#: Thermal time constant of the motor case [s]; and the rise at full load [degC].
THERMAL_TAU_S = 120.0
THERMAL_RISE_C = 45.0
#: Seconds of silence after which a half-received packet is abandoned (a servo's
#: inter-byte timeout; the SDK's own packet timeout is ~34 ms).
PACKET_IDLE_S = 0.02
#: Period of the motion model while the bus is idle [s].
STEP_PERIOD_S = 0.005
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


class ServoBusEmulatorError(PickerError):
    """The emulator could not be set up (bad servo list, link path in the way)."""


class EmulatedServo:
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
        self.lock: threading.RLock = threading.RLock()
        self._firmware = firmware
        self._alarms: set[str] = set()
        self._pending: tuple[int, bytes] | None = None  # REG_WRITE (addr, data)
        self._pos = float(present_ticks)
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
            elif name == "present_temperature":
                self._temp = float(value)
            elif name in ("present_voltage", "present_input_voltage"):
                self._voltage = value / 10.0

    def _raw_write(self, name: str, value: int) -> None:
        r = self.table[name]
        self.memory[r.addr : r.end] = r.encode(value)

    def _get(self, name: str, default: int = 0) -> int:
        if not self.table.has(name):
            return default
        r = self.table[name]
        return r.decode(self.memory[r.addr : r.end])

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
            return bool(self._alarm_bits() & self._get("shutdown"))
        return bool(self._get("hardware_error_status") & self._get("shutdown"))

    def _update_alarm_registers(self) -> None:
        if self.protocol >= 2:
            latched = self._get("hardware_error_status") | self._alarm_bits()
            self._raw_write("hardware_error_status", latched)
        if self._shutdown_active():
            self._raw_write("torque_enable", 0)
            self._vel = 0.0

    def status_error(self, result: str | None = None) -> int:
        """The status packet's error byte for an instruction that ended with ``result``."""
        if self.protocol < 2:
            return self._alarm_bits() | (_P1_RESULT_BITS[result] if result else 0)
        alert = ALERT_BIT_P2 if self._get("hardware_error_status") else 0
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
        self._vel = 0.0
        if self.table.has("torque_limit"):
            self._raw_write("torque_limit", self._get("max_torque", 1023))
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
            sid, baud = self.id, self._get("baud_rate")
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
        torque_on = self._get("torque_enable") == 1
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
                self._vel = 0.0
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
        if self._get("moving"):
            return "result_fail"
        self._pos = math.fmod(self._pos, TICKS_PER_REV)
        if self._pos < 0:
            self._pos += TICKS_PER_REV
        self._publish()
        return None

    # ----------------------------------------------------------------- motion model

    def speed_limit(self) -> float:
        """Speed the goal is followed at [ticks/s]: moving speed (P1, 0 = no-load speed) or
        profile velocity (P2, 0 = velocity limit), never above the no-load speed."""
        if self.protocol < 2:
            ms = self._get("moving_speed") & 0x3FF
            rpm = ms * 0.114 if ms else NO_LOAD_RPM
        else:
            pv = self._get("profile_velocity") or self._get("velocity_limit")
            rpm = pv * 0.229
        return min(rpm, NO_LOAD_RPM) * TICKS_PER_REV / 60.0

    def step(self, dt: float) -> None:
        """Advance the motion model by ``dt`` seconds and publish present_* registers."""
        if dt <= 0:
            return
        with self.lock:
            self._elapsed += dt
            torque = self._get("torque_enable") == 1
            vmax = self.speed_limit()
            if torque:
                goal = float(self._get("goal_position"))
                if self.protocol < 2:
                    goal = min(max(goal, 0.0), 4095.0)
                err = goal - self._pos
                move = max(-vmax * dt, min(vmax * dt, err))
                self._pos += move
                self._vel = move / dt
                # Load: what the world puts on the horn plus friction while moving.
                v_frac = self._vel / (NO_LOAD_RPM * TICKS_PER_REV / 60.0)
                self._load = max(-1.0, min(1.0, self.external_load + 0.15 * v_frac))
            else:
                self._vel = 0.0
                self._load = 0.0
            # First-order thermal model towards ambient + rise * |load|.
            target = AMBIENT_C + THERMAL_RISE_C * abs(self._load)
            self._temp += (target - self._temp) * (1.0 - math.exp(-dt / THERMAL_TAU_S))
            too_hot = self._temp > self._get("temperature_limit", 80)
            if too_hot and "overheating" not in self._alarms:
                self._alarms.add("overheating")
                self._update_alarm_registers()
            self._publish()

    def _publish(self) -> None:
        """Write the model's state into the present_* registers."""
        pos = round(self._pos)
        rpm = self._vel * 60.0 / TICKS_PER_REV
        if self.protocol < 2:
            self._raw_write("present_position", min(max(pos, 0), 0xFFFF))
            speed = min(round(abs(rpm) / 0.11), 1023)
            self._raw_write("present_speed", speed | (1024 if rpm < 0 and speed else 0))
            load = min(round(abs(self._load) * 1000), 1023)
            self._raw_write("present_load", load | (1024 if self._load < 0 and load else 0))
            self._raw_write("present_voltage", round(self._voltage * 10))
        else:
            self._raw_write("present_position", pos)
            self._raw_write("present_velocity", round(rpm / 0.229))
            if self.table.has("present_load"):
                self._raw_write("present_load", round(self._load * 1000))
            else:  # X-series report current: full load ~ the current limit.
                self._raw_write("present_current", round(self._load * self._get("current_limit")))
            self._raw_write("present_input_voltage", round(self._voltage * 10))
            self._raw_write("position_trajectory", round(self._get("goal_position")))
            self._raw_write("velocity_trajectory", round(rpm / 0.229))
        self._raw_write("present_temperature", round(self._temp))
        goal = self._get("goal_position")
        moving = self._get("torque_enable") == 1 and abs(goal - self._pos) >= 0.5
        self._raw_write("moving", int(moving))
        if self.table.has("moving_status"):
            in_position = abs(goal - self._pos) < 0.5
            self._raw_write("moving_status", int(in_position) | (int(moving) << 1))
        self._raw_write("realtime_tick", int(self._elapsed * 1000) % 32768)

    def __repr__(self) -> str:
        return f"EmulatedServo(id={self.id}, model={self.model!r}, pos={self._pos:.1f})"


class ServoBusEmulator:
    """Servos answering on a pseudo-terminal, with optional fault injection.

    Args:
        servos: a servo map (one servo per joint and the gripper, each at its zero offset,
            i.e. the arm at q = 0) or the servos themselves.
        drop: probability that a status packet is not sent.
        corrupt: probability that one byte of a status packet is flipped.
        seed: seed of the fault-injection random generator.
        link: also make a symlink at this path to the pty (removed on :meth:`stop`).
        clock: time base of the motion model (default: wall clock).
        initial_ticks: initial present positions by ID, overriding the zero offsets.
        registers: initial register values for every servo made from a servo map.

    Attributes:
        port: the pty's slave device path, for ``serial.Serial`` / ``PortHandler``.
        stats: counters: ``packets_in`` (valid packets parsed), ``answered``, ``dropped``,
            ``corrupted``, ``bad_checksum``, ``garbage_bytes``, ``ignored`` (valid but for
            no servo here, or for a silent one), ``errors`` (status packets with an error
            set), ``tx_overflow`` (status bytes the reader never took), ``internal_errors``
            (exceptions the serving thread survived: emulator bugs, see ``last_error``).
        on_step: called with ``{id: present position ticks}`` after every motion step, so
            the simulated arm can follow the emulated joints.
    """

    def __init__(
        self,
        servos: ServoMap | Sequence[EmulatedServo],
        *,
        drop: float = 0.0,
        corrupt: float = 0.0,
        seed: int = 0,
        link: str | Path | None = None,
        clock: Clock | None = None,
        initial_ticks: dict[int, int] | None = None,
        registers: dict[str, int] | None = None,
    ) -> None:
        if isinstance(servos, ServoMap):
            ticks = dict(initial_ticks or {})
            servos = [
                EmulatedServo(
                    s.id,
                    s.model,
                    present_ticks=ticks.get(s.id, s.zero_offset_ticks),
                    registers=registers,
                )
                for s in servos.servos
            ]
        elif initial_ticks:
            for s in servos:
                if s.id in initial_ticks:
                    s.write("present_position", initial_ticks[s.id])
                    s.write("goal_position", initial_ticks[s.id])
        servos = list(servos)
        if not servos:
            raise ServoBusEmulatorError("no servos to emulate")
        protocols = {s.protocol for s in servos}
        if len(protocols) != 1:
            raise ServoBusEmulatorError(
                f"one bus speaks one protocol; servos use {sorted(protocols)}: "
                + ", ".join(f"ID {s.id} {s.model}" for s in servos)
            )
        ids = [s.id for s in servos]
        if len(set(ids)) != len(ids):
            raise ServoBusEmulatorError(f"duplicate servo IDs in {ids}")
        for name, p in (("drop", drop), ("corrupt", corrupt)):
            if not 0.0 <= p <= 1.0:
                raise ServoBusEmulatorError(f"{name} probability must be in [0, 1], got {p}")
        self.protocol: float = protocols.pop()
        self._servos = servos
        self.lock = threading.RLock()
        for s in servos:
            s.lock = self.lock
        self.drop = drop
        self.corrupt = corrupt
        self._rng = random.Random(seed)
        self.clock: Clock = clock or WallClock()
        self.on_step: Callable[[dict[int, int]], None] | None = None
        self.stats: dict[str, int] = dict.fromkeys(
            (
                "packets_in",
                "answered",
                "dropped",
                "corrupted",
                "bad_checksum",
                "garbage_bytes",
                "ignored",
                "errors",
                "tx_overflow",
                "internal_errors",
            ),
            0,
        )
        #: The last exception the serving thread survived (a bug; counted in stats too).
        self.last_error: BaseException | None = None
        self._parser = pk.PacketParser(self.protocol)
        self._alarm_schedule: list[tuple[float, int, str]] = []
        self._link = Path(link) if link is not None else None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._master, self._slave = os.openpty()
        # Raw mode on the slave: no echo, no CR/LF mapping, no ^C or ^S handling, so every
        # byte (0x03, 0x0D, 0x11, ...) passes unchanged even before a client sets the port up.
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port: str = os.ttyname(self._slave)

    # ----------------------------------------------------------------- servos

    @property
    def servos(self) -> dict[int, EmulatedServo]:
        """Servos by their current ID (an ID written over the bus moves the entry)."""
        return {s.id: s for s in self._servos}

    def schedule_alarm(self, servo_id: int, name: str, after_s: float) -> None:
        """Raise alarm ``name`` on servo ``servo_id`` once ``after_s`` seconds have passed
        on the emulator's clock."""
        if servo_id not in self.servos:
            raise ServoBusEmulatorError(f"no servo with ID {servo_id} on this bus")
        names = self.servos[servo_id].alarm_names
        if name not in names:
            raise ServoBusEmulatorError(
                f"servo {servo_id}: no alarm {name!r} on protocol {self.protocol}; "
                f"known: {', '.join(names)}"
            )
        with self.lock:
            self._alarm_schedule.append((self.clock.now() + after_s, servo_id, name))

    def step(self, dt: float) -> None:
        """Advance every servo's motion by ``dt`` seconds (the thread does this itself)."""
        now = self.clock.now()
        with self.lock:
            due = [a for a in self._alarm_schedule if a[0] <= now]
            self._alarm_schedule = [a for a in self._alarm_schedule if a[0] > now]
            for _, sid, name in due:
                if sid in self.servos:
                    self.servos[sid].inject_alarm(name)
            for s in self._servos:
                s.step(dt)
            positions = {s.id: s.read("present_position") for s in self._servos}
        if self.on_step is not None:
            self.on_step(positions)

    # ----------------------------------------------------------------- packet handling

    def process(self, data: bytes) -> list[tuple[float, bytes]]:
        """Handle bytes from the line; return ``(delay_s, status_packet)`` to send in order.

        Pure with respect to the pty, so it is testable without one; fault injection and
        stats apply here.
        """
        pkts = self._parser.feed(data)
        return self._handle_all(pkts)

    def _handle_all(self, pkts: list[pk.Packet]) -> list[tuple[float, bytes]]:
        out: list[tuple[float, bytes]] = []
        with self.lock:
            for p in pkts:
                self.stats["packets_in"] += 1
                for delay, sid, error, data in self._handle(p):
                    raw = pk.status_packet(self.protocol, sid, error, data)
                    if error:
                        self.stats["errors"] += 1
                    if self.drop and self._rng.random() < self.drop:
                        self.stats["dropped"] += 1
                        continue
                    if self.corrupt and self._rng.random() < self.corrupt:
                        raw = bytearray(raw)
                        raw[self._rng.randrange(len(raw))] ^= 1 << self._rng.randrange(8)
                        raw = bytes(raw)
                        self.stats["corrupted"] += 1
                    out.append((delay, raw))
            self.stats["bad_checksum"] = self._parser.bad_checksum
            self.stats["garbage_bytes"] = self._parser.garbage
        return out

    def _answers(self, servo: EmulatedServo, kind: str) -> bool:
        """Whether the status return level lets ``servo`` answer a ``kind`` instruction."""
        level = servo._get("status_return_level", 2)
        return kind == "ping" or (kind == "read" and level >= 1) or level >= 2

    def _handle(self, p: pk.Packet) -> list[_Answer]:
        """Execute one instruction; return the answers ``(delay_s, id, error, data)``."""
        by_id = {s.id: s for s in self._servos if not s.silent}
        p2 = self.protocol >= 2
        bcast = p.id == pk.BROADCAST_ID
        targets = list(by_id.values()) if bcast else [by_id[p.id]] if p.id in by_id else []
        inst, prm = p.instruction, p.params
        answers: list[_Answer] = []

        def reply(servo: EmulatedServo, kind: str, result: str | None, data: bytes = b"") -> None:
            if self._answers(servo, kind):
                answers.append(_answer(servo, result, data))

        if inst in (pk.SYNC_READ, pk.SYNC_WRITE, pk.BULK_READ, pk.BULK_WRITE):
            if not bcast or (not p2 and inst in (pk.SYNC_READ, pk.BULK_WRITE)):
                self.stats["ignored"] += 1
                return []
            return self._group(p, by_id)
        if not targets:
            self.stats["ignored"] += 1
            return []
        # Broadcast gets no status, except PING on Protocol 2.0 (each servo in ID order).
        silent_bcast = bcast and not (p2 and inst == pk.PING)
        for s in sorted(targets, key=lambda s: s.id):
            addr_len = 2 if p2 else 1
            if inst == pk.PING:
                data = b""
                if p2:
                    data = s.memory[0:2] + bytes([s._get("firmware_version")])
                if not silent_bcast:
                    reply(s, "ping", None, bytes(data))
            elif inst == pk.READ:
                if bcast:
                    continue
                if len(prm) != 2 * addr_len:
                    reply(s, "read", "data_length" if p2 else "instruction")
                    continue
                addr = int.from_bytes(prm[:addr_len], "little")
                n = int.from_bytes(prm[addr_len:], "little")
                result, data = s.read_bytes(addr, n)
                reply(s, "read", result, data)
            elif inst in (pk.WRITE, pk.REG_WRITE):
                if len(prm) <= addr_len:
                    result: str | None = "data_length" if p2 else "instruction"
                else:
                    addr = int.from_bytes(prm[:addr_len], "little")
                    data = bytes(prm[addr_len:])
                    result = s.check_write(addr, data)
                    if result is None:
                        if inst == pk.WRITE:
                            s.apply_write(addr, data)
                        else:
                            s.register_write(addr, data)
                if not silent_bcast:
                    reply(s, "write", result)
            elif inst == pk.ACTION:
                ok = s.action()
                if not silent_bcast:
                    reply(s, "write", None if ok else "instruction")
            elif inst == pk.REBOOT:
                if not silent_bcast:
                    reply(s, "write", None)
                s.reboot()
            elif inst == pk.FACTORY_RESET:
                option = prm[0] if prm else 0xFF
                if p2 and option not in (0x01, 0x02, 0xFF):
                    if not silent_bcast:
                        reply(s, "write", "range")
                    continue
                if not silent_bcast:
                    # Answer before the reset: the status carries the ID the host asked for.
                    reply(s, "write", None)
                s.factory_reset(option)
            elif inst == pk.CLEAR and p2:
                result = "range"
                if bytes(prm) == b"\x01DXL\x22":
                    result = s.clear_multi_turn()
                if not silent_bcast:
                    reply(s, "write", result)
            else:
                if not silent_bcast:
                    reply(s, "write", "instruction")
        return answers

    def _group(self, p: pk.Packet, by_id: dict[int, EmulatedServo]) -> list[_Answer]:
        """SYNC_READ / SYNC_WRITE / BULK_READ / BULK_WRITE (broadcast ID only)."""
        p2 = self.protocol >= 2
        prm = bytes(p.params)
        answers: list[_Answer] = []
        inst = p.instruction
        try:
            if inst == pk.SYNC_READ:  # P2: addr(2) len(2) id...
                addr, n = _u16(prm, 0), _u16(prm, 2)
                for sid in prm[4:]:
                    self._group_read(by_id.get(sid), addr, n, answers)
            elif inst == pk.BULK_READ and p2:  # (id addr(2) len(2))...
                for i in range(0, len(prm) - 4, 5):
                    self._group_read(by_id.get(prm[i]), _u16(prm, i + 1), _u16(prm, i + 3), answers)
            elif inst == pk.BULK_READ:  # P1: 0x00 (len id addr)...
                for i in range(1, len(prm) - 2, 3):
                    self._group_read(by_id.get(prm[i + 1]), prm[i + 2], prm[i], answers)
            elif inst == pk.SYNC_WRITE:  # P1: addr len (id data)...; P2: addr(2) len(2) ...
                w = 2 if p2 else 1
                addr = int.from_bytes(prm[:w], "little")
                n = int.from_bytes(prm[w : 2 * w], "little")
                if n == 0:
                    return []
                for i in range(2 * w, len(prm) - n, n + 1):
                    self._group_write(by_id.get(prm[i]), addr, prm[i + 1 : i + 1 + n])
            elif inst == pk.BULK_WRITE:  # P2: (id addr(2) len(2) data)...
                i = 0
                while i + 5 <= len(prm):
                    sid, addr, n = prm[i], _u16(prm, i + 1), _u16(prm, i + 3)
                    if n == 0 or i + 5 + n > len(prm):
                        break
                    self._group_write(by_id.get(sid), addr, prm[i + 5 : i + 5 + n])
                    i += 5 + n
        except IndexError:  # malformed parameters: a real servo ignores the packet
            self.stats["ignored"] += 1
            return answers
        return answers

    def _group_read(
        self,
        servo: EmulatedServo | None,
        addr: int,
        n: int,
        answers: list[_Answer],
    ) -> None:
        if servo is None or not self._answers(servo, "read"):
            return
        result, data = servo.read_bytes(addr, n)
        answers.append(_answer(servo, result, data))

    def _group_write(self, servo: EmulatedServo | None, addr: int, data: bytes) -> None:
        if servo is not None and len(data) and servo.check_write(addr, data) is None:
            servo.apply_write(addr, data)

    # ----------------------------------------------------------------- the pty thread

    def start(self) -> ServoBusEmulator:
        """Serve the pty from a background thread; returns self."""
        if self._thread is not None:
            return self
        if self._link is not None:
            if self._link.is_symlink() or self._link.exists():
                if not self._link.is_symlink():
                    raise ServoBusEmulatorError(f"--link {self._link}: exists and is not a symlink")
                self._link.unlink()
            self._link.symlink_to(self.port)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="servo-bus-emulator", daemon=True)
        self._thread.start()
        return self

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
        if self._link is not None and self._link.is_symlink():
            with contextlib.suppress(OSError):
                if os.readlink(self._link) == self.port:
                    self._link.unlink()

    def __enter__(self) -> ServoBusEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._serve()
            except Exception as e:  # keep serving: a stalled bus hangs the driver under test
                self.stats["internal_errors"] += 1
                self.last_error = e
                self._parser = pk.PacketParser(self.protocol)

    def _serve(self) -> None:
        last_rx = time.monotonic()
        last_step = self.clock.now()
        while not self._stop.is_set():
            r, _, _ = select.select([self._master], [], [], STEP_PERIOD_S)
            replies: list[tuple[float, bytes]] = []
            if r:
                try:
                    data = os.read(self._master, 4096)
                except (BlockingIOError, InterruptedError):
                    data = b""
                except OSError:  # EIO: no reader on the slave side; wait for one
                    time.sleep(STEP_PERIOD_S)
                    data = b""
                if data:
                    last_rx = time.monotonic()
                    replies = self.process(data)
            elif self._parser.pending and time.monotonic() - last_rx > PACKET_IDLE_S:
                replies = self._handle_all(self._parser.expire())
            wait = 0.1
            for delay, raw in replies:
                if self._stop.is_set():
                    break
                if delay > 0:
                    time.sleep(delay)
                # Once the reader has stalled, drop the rest of this batch at once.
                if not self._send(raw, wait):
                    wait = 0.0
            now = self.clock.now()
            if now - last_step >= STEP_PERIOD_S or now < last_step:
                self.step(max(now - last_step, 0.0))
                last_step = now

    def _send(self, raw: bytes, wait: float) -> bool:
        """Write a status packet; give up (and count it) if nobody reads for ``wait`` s."""
        view = memoryview(raw)
        deadline = time.monotonic() + wait
        while view:
            try:
                n = os.write(self._master, view)
                view = view[n:]
            except (BlockingIOError, InterruptedError):
                left = deadline - time.monotonic()
                if left <= 0 or not select.select([], [self._master], [], left)[1]:
                    self.stats["tx_overflow"] += len(view)
                    return False
            except OSError:
                self.stats["tx_overflow"] += len(view)
                return False
        self.stats["answered"] += 1
        return True


#: One status packet to send: (return delay [s], ID, error byte, data).
_Answer = tuple[float, int, int, bytes]


def _answer(servo: EmulatedServo, result: str | None, data: bytes) -> _Answer:
    # ID, error and delay as they are now: a REBOOT or FACTORY_RESET that follows changes them.
    delay = servo._get("return_delay_time") * 2e-6
    return delay, servo.id, servo.status_error(result), bytes(data)


def _u16(b: bytes, i: int) -> int:
    if i + 2 > len(b):
        raise IndexError(i)
    return b[i] | b[i + 1] << 8


def emulator_from_servo_map(path: str | Path, **kwargs: object) -> ServoBusEmulator:
    """An emulator for the servos of a servo map file (see :class:`ServoBusEmulator`)."""
    return ServoBusEmulator(load_servo_map(path), **kwargs)  # type: ignore[arg-type]
