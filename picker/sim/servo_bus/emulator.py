"""The emulated bus: servos on one line, packets in and status packets out, fault injection.

:class:`ServoBusEmulator` is transport-free at its core: :meth:`ServoBusEmulator.process`
takes the bytes a host sent and returns the status packets to send back, and the servos'
motion advances on the emulator's clock (:meth:`ServoBusEmulator.advance`). A link carries
the bytes: a pseudo-terminal served by a thread (:mod:`picker.sim.servo_bus.link`, what the
real driver and the SDK open as they open ``/dev/ttyUSB0``) or an in-process pyserial port
(:mod:`picker.sim.servo_bus.local`, for deterministic tests).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from picker.clock import WallClock
from picker.dynamixel import packets as pk
from picker.dynamixel.servo_map import ServoMap, load_servo_map
from picker.interfaces import Clock
from picker.sim.servo_bus.dispatch import dispatch
from picker.sim.servo_bus.faults import StatusFaults, alarm_names
from picker.sim.servo_bus.motion import STEP_PERIOD_S, Obstacle
from picker.sim.servo_bus.roster import bus_servos
from picker.sim.servo_bus.servo import EmulatedServo, ServoBusEmulatorError

if TYPE_CHECKING:
    from picker.sim.servo_bus.link import PtyLink
    from picker.sim.servo_bus.local import LocalLink

#: The emulator's counters (see :class:`ServoBusEmulator`'s ``stats``).
STAT_KEYS = (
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
    "bytes_in",
    "bytes_out",
    "delayed",
)

#: Steps taken one by one when the emulator catches up with its clock; a longer gap is
#: first crossed in one step (the motion model is exact for constant-speed motion).
_MAX_SUBSTEPS = 400
#: The same on a real-time clock. Time spent catching up there is time not answering: a
#: host too loaded to step in real time (a step of 5 ms can cost 4 ms of CPU) fell ever
#: further behind, and every status packet came too late. Behind by more than this, the
#: motion is stepped coarser rather than late.
_MAX_SUBSTEPS_REALTIME = 2


class ServoBusEmulator:
    """Servos answering on a link (a pseudo-terminal by default), with fault injection.

    Args:
        servos: a servo map (one servo per joint and the gripper, each at its zero offset,
            i.e. the arm at q = 0) or the servos themselves.
        drop: probability that a status packet is not sent.
        corrupt: probability that one byte of a status packet is flipped.
        seed: seed of the fault-injection random generator.
        link: also make a symlink at this path to the pty (removed on :meth:`stop`).
        clock: time base of the motion model (default: wall clock). A stepped clock
            (:class:`~picker.clock.SimClock`) makes the motion deterministic: the servos
            move only as that clock's time passes, and the emulator advances with it.
        initial_ticks: initial present positions by ID, overriding the zero offsets.
        registers: initial register values for every servo made from a servo map.
        transport: ``"pty"`` (a pseudo-terminal served by a thread) or ``"local"`` (an
            in-process pyserial port, ``emu://N``: no thread, no timing but the clock's).

    Attributes:
        port: what to open: the pty's slave device path, or the ``emu://`` URL.
        stats: counters: ``packets_in`` (valid packets parsed), ``answered``, ``dropped``,
            ``corrupted``, ``bad_checksum``, ``garbage_bytes``, ``ignored`` (valid but for
            no servo here, or for a silent one), ``errors`` (status packets with an error
            set), ``tx_overflow`` (status bytes the reader never took), ``internal_errors``
            (exceptions the serving thread survived: emulator bugs, see ``last_error``),
            ``delayed`` (instructions answered late, :meth:`delay_status`), ``bytes_in`` /
            ``bytes_out`` (bytes of instructions received, of status packets sent: what
            the line carried).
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
        transport: Literal["pty", "local"] = "pty",
    ) -> None:
        servos, protocol = bus_servos(servos, initial_ticks, registers)
        if transport not in ("pty", "local"):
            raise ServoBusEmulatorError(f"transport must be 'pty' or 'local', got {transport!r}")
        self.protocol: float = protocol
        self._servos = servos
        self.lock = threading.RLock()
        for s in servos:
            s.lock = self.lock
        #: Dropped, corrupted and late status packets (:mod:`~picker.sim.servo_bus.faults`).
        self.faults = StatusFaults(drop, corrupt, seed)
        self.clock: Clock = clock or WallClock()
        self._t_model = self.clock.now()
        self.on_step: Callable[[dict[int, int]], None] | None = None
        self.stats: dict[str, int] = dict.fromkeys(STAT_KEYS, 0)
        #: The last exception the serving thread survived (a bug; counted in stats too).
        self.last_error: BaseException | None = None
        self._parser = pk.PacketParser(self.protocol)
        self._alarm_schedule: list[tuple[float, int, str]] = []
        self.transport = transport
        if transport == "pty":
            from picker.sim.servo_bus.link import PtyLink

            self._link: PtyLink | LocalLink = PtyLink(self, symlink=link)
        else:
            from picker.sim.servo_bus.local import LocalLink

            self._link = LocalLink(self)
        self._restore_timer: threading.Timer | None = None
        subscribe = getattr(self.clock, "subscribe", None)
        self._stepped = subscribe is not None  # a stepped clock: no hurry to catch up
        if subscribe is not None:
            subscribe(self.advance)  # a stepped clock: move as its time passes

    # ----------------------------------------------------------------- servos

    @property
    def port(self) -> str:
        """What to open: the pty's slave device path, or the ``emu://`` URL (after
        :meth:`restore_port`, the path of the new pty; see there)."""
        return self._link.port

    @property
    def servos(self) -> dict[int, EmulatedServo]:
        """Servos by their current ID (an ID written over the bus moves the entry)."""
        return {s.id: s for s in self._servos}

    def set_obstacle(self, servo_id: int, obstacle: Obstacle | None) -> None:
        """Put something in a servo's way (None takes it away).

        ``obstacle(servo_id, ticks)`` is asked, each motion step, where the horn would
        move to (``ticks``, float); it returns where it is blocked instead, or None. A
        blocked servo stalls there and pushes with the torque its position error calls
        for, up to its torque limit, as a stalled MX-28 reports in present_load.
        """
        if servo_id not in self.servos:
            raise ServoBusEmulatorError(f"no servo with ID {servo_id} on this bus")
        with self.lock:
            self.servos[servo_id].obstacle = obstacle

    def set_travel(self, servo_id: int, ends: tuple[float, float] | None) -> None:
        """Hard stops ``(low, high)`` in ticks, where the servo's horn stalls (its load
        rising as at an obstacle) whatever its goal; None takes them away."""
        if servo_id not in self.servos:
            raise ServoBusEmulatorError(f"no servo with ID {servo_id} on this bus")
        if ends is not None and not ends[0] <= ends[1]:
            raise ServoBusEmulatorError(f"hard stops {ends} of ID {servo_id}: low above high")
        with self.lock:
            self.servos[servo_id].travel = None if ends is None else (ends[0], ends[1])

    # ----------------------------------------------------------------- faults (API)

    def inject_alarm(self, servo_id: int, alarm: str | int) -> None:
        """Raise an alarm on a servo now, as its own protection does mid-move.

        Args:
            alarm: a name (``"overload"``, ``"overheating"``, ``"input_voltage"``, ...) or
                the bits as the servo reports them (Protocol 1.0: the status error byte's
                alarm bits; 2.0: Hardware Error Status), e.g. ``0x20``: overload on both.

        Torque goes off where the servo's Shutdown register selects the alarm (an MX-28's
        default: overload and overheating), and every status packet carries it from now.
        """
        servo = self._servo(servo_id)
        with self.lock:
            for name in alarm_names(alarm, servo.alarm_names, self.protocol):
                servo.inject_alarm(name)

    def clear_alarm(self, servo_id: int) -> None:
        """The alarm's cause is gone and the servo was restarted (P2's Hardware Error
        Status is latched until then): torque off, goal = present, no alarm."""
        servo = self._servo(servo_id)
        with self.lock:
            servo.clear_alarm()
            servo.reboot()

    def drop_port(self, seconds: float | None = None) -> None:
        """The port vanishes now, as an unplugged USB adapter's does: every read and write
        of a session that has it open fails (the driver's ``PortLostError``), and the path
        is gone (``PortNotFoundError``) until it comes back, after ``seconds`` of wall
        time or at :meth:`restore_port` (None: only then). The servos keep their state."""
        if seconds is not None and not (math.isfinite(seconds) and 0 <= seconds <= 3600):
            raise ServoBusEmulatorError(f"drop_port: seconds must be in [0, 3600], got {seconds}")
        self._cancel_restore()
        self._link.drop()
        if seconds is not None:
            self._restore_timer = threading.Timer(seconds, self._link.restore)
            self._restore_timer.daemon = True
            self._restore_timer.start()

    def restore_port(self) -> str:
        """The port is back (no-op if it is up); returns :attr:`port`, to open again in a
        new session. The ``emu://`` URL and a ``link`` symlink stay the same; a pty gets its
        old number back where the kernel has it free (it hands out the lowest free number,
        and a session still holding the old pty open keeps that one taken)."""
        self._cancel_restore()
        self._link.restore()
        return self.port

    def _cancel_restore(self) -> None:
        if self._restore_timer is not None:
            self._restore_timer.cancel()
            self._restore_timer = None

    def _servo(self, servo_id: int) -> EmulatedServo:
        if servo_id not in self.servos:
            raise ServoBusEmulatorError(f"no servo with ID {servo_id} on this bus")
        return self.servos[servo_id]

    def schedule_alarm(self, servo_id: int, name: str, after_s: float) -> None:
        """Raise alarm ``name`` on servo ``servo_id`` once ``after_s`` seconds have passed
        on the emulator's clock."""
        if servo_id not in self.servos:
            raise ServoBusEmulatorError(f"no servo with ID {servo_id} on this bus")
        if not (math.isfinite(after_s) and after_s >= 0):
            raise ServoBusEmulatorError(f"alarm delay must be finite and >= 0, got {after_s}")
        names = self.servos[servo_id].alarm_names
        if name not in names:
            raise ServoBusEmulatorError(
                f"servo {servo_id}: no alarm {name!r} on protocol {self.protocol}; "
                f"known: {', '.join(names)}"
            )
        with self.lock:
            self._alarm_schedule.append((self.clock.now() + after_s, servo_id, name))

    def delay_status(self, seconds: float, *, count: int = 1, servo_id: int | None = None) -> None:
        """Answer the next ``count`` instructions (of those ``servo_id`` answers, or of
        any) ``seconds`` late: a loaded host or a slow adapter, as a driver's timeout sees
        it. The first status packet of each waits; a group read's others follow it.
        """
        if servo_id is not None and servo_id not in self.servos:
            raise ServoBusEmulatorError(f"no servo with ID {servo_id} on this bus")
        with self.lock:
            self.faults.delay_status(seconds, count=count, servo_id=servo_id)

    @property
    def drop(self) -> float:
        """Probability that a status packet is not sent."""
        return self.faults.drop

    @property
    def corrupt(self) -> float:
        """Probability that one bit of a status packet is flipped."""
        return self.faults.corrupt

    def advance(self) -> None:
        """Step the motion up to the clock's present, in :data:`STEP_PERIOD_S` steps."""
        with self.lock:
            now = self.clock.now()
            n = math.floor((now - self._t_model) / STEP_PERIOD_S + 1e-9)
            if n <= 0:
                self._t_model = min(self._t_model, now)
                return
            k, most = n, _MAX_SUBSTEPS if self._stepped else _MAX_SUBSTEPS_REALTIME
            if k > most:
                self.step((k - most) * STEP_PERIOD_S)
                k = most
            for _ in range(k):
                self.step(STEP_PERIOD_S)
            self._t_model += n * STEP_PERIOD_S

    def step(self, dt: float) -> None:
        """Advance every servo's motion by ``dt`` seconds (:meth:`advance` does this as the
        clock runs) and fire the alarms that are due."""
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

        Pure with respect to the link, so it is testable without one; fault injection and
        stats apply here. The servos first catch up with the clock, so the answers say
        where they are now.
        """
        self.advance()
        with self.lock:
            self.stats["bytes_in"] += len(data)
            return self._handle_all(self._parser.feed(data))

    @property
    def pending(self) -> bool:
        """Part of a packet has arrived and waits for the rest."""
        return bool(self._parser.pending)

    def expire(self) -> list[tuple[float, bytes]]:
        """The line went idle mid-packet: abandon it, and answer what its bytes held."""
        with self.lock:
            return self._handle_all(self._parser.expire())

    def reset_parser(self) -> None:
        """Forget a half-parsed packet (after an internal error)."""
        self._parser = pk.PacketParser(self.protocol)

    def _handle_all(self, pkts: list[pk.Packet]) -> list[tuple[float, bytes]]:
        out: list[tuple[float, bytes]] = []
        for p in pkts:
            self.stats["packets_in"] += 1
            answers = dispatch(p, self.protocol, self._servos, self.stats)
            late = self.faults.lateness([a[1] for a in answers]) if answers else 0.0
            if late:
                self.stats["delayed"] += 1
            for delay, sid, error, data in answers:
                raw = pk.status_packet(self.protocol, sid, error, data)
                if error:
                    self.stats["errors"] += 1
                sent = self.faults.apply(raw, self.stats)
                if sent is None:
                    continue
                self.stats["bytes_out"] += len(sent)
                out.append((delay + late, sent))
                late = 0.0  # the rest of the batch follows the first at once
        self.stats["bad_checksum"] = self._parser.bad_checksum
        self.stats["garbage_bytes"] = self._parser.garbage
        return out

    # ----------------------------------------------------------------- lifecycle

    def start(self) -> ServoBusEmulator:
        """Start serving the link (the pty's thread); returns self. After :meth:`stop`, the
        servos answer again as they were (a restarted emulator), on a new pty."""
        self._link.start()
        return self

    def stop(self) -> None:
        """Stop serving, close the link and remove the symlink. Idempotent."""
        self._cancel_restore()
        self._link.stop()

    @property
    def serving(self) -> bool:
        """The link is up (the pty's thread is alive)."""
        return self._link.serving

    def __enter__(self) -> ServoBusEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def emulator_from_servo_map(path: str | Path, **kwargs: object) -> ServoBusEmulator:
    """An emulator for the servos of a servo map file (see :class:`ServoBusEmulator`)."""
    return ServoBusEmulator(load_servo_map(path), **kwargs)  # type: ignore[arg-type]
