"""An emulated Dynamixel bus on a pseudo-terminal, for hardware-in-the-loop runs and tests.

:class:`ServoBusEmulator` opens a pty (``os.openpty``) and answers on it as the servos of a
servo map would: each :class:`EmulatedServo` holds its model's control table as bytes
(:mod:`picker.dynamixel.control_table`), follows its goal position at the profile velocity
(P2) / moving speed (P1), and reports present position, velocity, load, temperature and the
moving flag. The real driver (or the official SDK) opens :attr:`ServoBusEmulator.port` as it
would ``/dev/ttyUSB0``::

    with emulator_from_servo_map("hardware/arm4.toml") as bus:
        port = dynamixel_sdk.PortHandler(bus.port)

The package, one concept per module: :mod:`~picker.sim.servo_bus.servo` (one servo's
control table and firmware rules), :mod:`~picker.sim.servo_bus.motion` (its motion, load
and temperature), :mod:`~picker.sim.servo_bus.dispatch` (the instruction table),
:mod:`~picker.sim.servo_bus.emulator` (the bus: servos, fault injection, the clock),
:mod:`~picker.sim.servo_bus.roster` (its servos, checked together),
:mod:`~picker.sim.servo_bus.link` (the pty and its thread) and
:mod:`~picker.sim.servo_bus.local` (an in-process ``emu://`` port for deterministic tests).

Faults (:mod:`~picker.sim.servo_bus.faults`), for tests and the fault-soak bench:

- ``drop`` / ``corrupt``: probabilities per status packet (a noisy line);
- :meth:`ServoBusEmulator.delay_status` ``(seconds, count=1, servo_id=None)``: the next
  instructions answered late, as from a loaded host;
- :meth:`ServoBusEmulator.inject_alarm` ``(servo_id, name_or_bits)``: an alarm now, e.g.
  ``0x20`` overload mid-move (torque off where the Shutdown register says, as an MX-28
  does); :meth:`ServoBusEmulator.schedule_alarm` after N seconds on the emulator's clock;
  :meth:`ServoBusEmulator.clear_alarm` (cause gone, servo restarted);
- :meth:`ServoBusEmulator.drop_port` ``(seconds=None)``: the port vanishes (an unplugged
  adapter: the driver's ``PortLostError``, then ``PortNotFoundError`` for new sessions)
  and comes back after ``seconds`` or at :meth:`ServoBusEmulator.restore_port`, which
  returns the port to open again (the same ``emu://`` URL or ``link`` symlink; a bare pty
  its old number where the kernel has it free). ``stop()`` then ``start()`` is a
  restarted emulator: the same servos, on a new pty;
- :attr:`EmulatedServo.silent`: a disconnected servo.

Obstacles: :meth:`ServoBusEmulator.set_obstacle` stalls a servo where something blocks it
(fingers on a block), its present load rising towards its torque limit.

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
- Indirect addresses, wheel / velocity / multi-turn operating modes and the Lock register
  are not modelled; the goal is followed with a trapezoidal profile (profile / goal
  acceleration, 0 = unlimited: constant speed).
- A stalled servo's Moving flag clears once its profile has run to the goal (the horn is
  held back, the profile is done); P2's Moving Status then reads not in position.
"""

from picker.sim.servo_bus.dispatch import Answer, dispatch
from picker.sim.servo_bus.emulator import ServoBusEmulator, emulator_from_servo_map
from picker.sim.servo_bus.link import PACKET_IDLE_S, PtyLink
from picker.sim.servo_bus.local import LocalLink
from picker.sim.servo_bus.motion import (
    AMBIENT_C,
    NO_LOAD_RPM,
    STEP_PERIOD_S,
    THERMAL_RISE_C,
    THERMAL_TAU_S,
    Obstacle,
)
from picker.sim.servo_bus.servo import DEFAULT_FIRMWARE, EmulatedServo, ServoBusEmulatorError

__all__ = [
    "AMBIENT_C",
    "DEFAULT_FIRMWARE",
    "NO_LOAD_RPM",
    "PACKET_IDLE_S",
    "STEP_PERIOD_S",
    "THERMAL_RISE_C",
    "THERMAL_TAU_S",
    "Answer",
    "EmulatedServo",
    "LocalLink",
    "Obstacle",
    "PtyLink",
    "ServoBusEmulator",
    "ServoBusEmulatorError",
    "dispatch",
    "emulator_from_servo_map",
]
