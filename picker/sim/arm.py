"""The simulated arm: position-controlled servos on a deterministic clock, and grasping.

Each joint behaves like a Dynamixel in position mode: a reference moves towards the goal
under the joint's velocity and acceleration limits (a trapezoidal profile), the shaft
follows the reference with a first-order lag, and the encoder reports it quantised to the
servo's ticks. Time advances only through the clock (``SimClock.sleep``); the arm
integrates lazily up to ``clock.now()`` in fixed substeps, so runs are reproducible.

Grasping is kinematic: when the gripper closes on a block that sits between the fingers
(position and yaw within tolerance) the block attaches to the tool frame; when the gripper
opens it drops to the table where it is, and into the bin under it if there is one.

Feedback as an MX-28 gives it: fingers closing on a block stop at its width and the gripper
servo's load rises with the squeeze (goal past the block, up to the torque limit), while an
empty close runs to the closed position with no load. Joint loads come from the motion
(acceleration and speed), and each servo's temperature rises slowly with its load
(:mod:`picker.sim.servo_thermal`). A servo alarm can be injected (``inject_alarm``); the arm
then stops as the servo map's ``on_stop`` says and raises :class:`picker.errors.ServoAlarm`,
as the real driver does.
"""

from __future__ import annotations

import math

import numpy as np

from picker.dynamixel.servo_map import ServoMap
from picker.errors import PickerError, ServoAlarm
from picker.interfaces import (
    ArmStatus,
    Clock,
    GripperState,
    JointVector,
    ServoStatus,
    wait_until_arrived,
)
from picker.kinematics import ArmModel
from picker.sim.arm_faults import SimArmFaults
from picker.sim.grasp import Grasp, GraspTolerance
from picker.sim.servo_thermal import ServoLoadModel
from picker.sim.truth import HornTruth
from picker.sim.world import Block, World

#: Gripper load per metre that the goal lies past where the fingers stopped (the servo's
#: proportional position control pushing against the block), capped at the torque limit.
STALL_LOAD_PER_M = 60.0


class SimArm(SimArmFaults):
    """Simulated arm implementing :class:`picker.interfaces.Arm`.

    Goals and readings are both on the servos' tick grid (4096 per turn for the MX-28),
    as on the real bus.

    Args:
        servo_map: the arm's servo map (limits, velocity/acceleration limits, resolution).
        model: kinematic model of the same arm (for the tool pose while grasping).
        clock: the simulation clock that drives the motion.
        world: the blocks that can be grasped; None for an arm alone.
        q0: initial joint angles as the encoders read them [rad] (default all zero,
            clamped to the limits).
        tau: first-order lag of each shaft [s].
        horns: the servos as built (:func:`picker.sim.truth.horn_truth`): each reads its
            true angle plus its horn's offset and stalls at its hard stops; default: as
            drawn. Goals and readings stay in the servo map's (nominal) terms.
    """

    SUBSTEP = 0.001  # s

    def __init__(
        self,
        servo_map: ServoMap,
        model: ArmModel,
        clock: Clock,
        world: World | None = None,
        q0: np.ndarray | None = None,
        tau: float = 0.02,
        grasp: GraspTolerance | None = None,
        horns: HornTruth | None = None,
    ) -> None:
        if tuple(model.joint_names) != servo_map.joint_names:
            raise PickerError(
                f"{servo_map.path}: joints {servo_map.joint_names} differ from the URDF's "
                f"{model.joint_names}"
            )
        self.servo_map = servo_map
        self.model = model
        self.clock = clock
        self.world = world
        self.tau = tau
        self.joint_names = servo_map.joint_names
        self._lo, self._hi = servo_map.lower, servo_map.upper
        self._vmax = np.array([j.max_velocity for j in servo_map.joints])
        self._amax = np.array([j.max_acceleration for j in servo_map.joints])
        n = len(self.joint_names)
        self._off = horns.offset_rad if horns is not None else np.zeros(n)  # reading - true
        self._stop_lo = horns.lower if horns is not None else np.full(n, -math.inf)
        self._stop_hi = horns.upper if horns is not None else np.full(n, math.inf)
        self._grip_off = horns.gripper_offset_ticks if horns is not None else 0
        q = np.zeros(n) if q0 is None else np.asarray(q0, dtype=float)
        q = self._true(np.clip(q, self._lo, self._hi))
        self._q = q.copy()  # shaft angle
        self._ref = q.copy()  # profile reference
        self._ref_v = np.zeros_like(q)
        self._acc = np.zeros_like(q)
        self._goal = q.copy()  # in true angle, as the shafts go
        self._cmd = q.copy()  # as commanded (the servo map's terms)
        g = servo_map.gripper
        self._opening = g.max_opening
        self._opening_goal = g.max_opening
        self._opening_cmd = self._grip_shift(g.max_opening, 1)
        span_rad = abs(g.open_ticks - g.closed_ticks) * g.tick_rad
        self._opening_speed = g.max_velocity * g.max_opening / span_rad
        self._grasp = Grasp(world, grasp) if world is not None else None
        self._t = clock.now()
        self._enabled = False
        self._alarms: dict[int, tuple[str, ...]] = {}
        self._fault: PickerError | None = None
        self._fault_raised = False
        self._thermal = ServoLoadModel([j.id for j in servo_map.servos])
        if hasattr(clock, "subscribe"):
            clock.subscribe(self._advance)

    # -- Arm protocol ---------------------------------------------------------------------

    def read_positions(self) -> JointVector:
        """Encoder readings [rad], quantised to the servos' ticks.

        Raises:
            ServoAlarm: a servo raised an alarm since the last read (the arm has stopped).
        """
        self._advance()
        self._raise_new_fault()
        return self._reading(self._q)

    def _quantise(self, q: np.ndarray) -> np.ndarray:
        joints = self.servo_map.joints
        return np.array([j.ticks_to_rad(j.rad_to_ticks(v)) for j, v in zip(joints, q, strict=True)])

    def _reading(self, q_true: np.ndarray) -> np.ndarray:
        """What the encoders report of true angles: on the tick grid, plus each horn's
        offset (a whole number of ticks, so the grid is the same)."""
        return self._quantise(q_true) + self._off

    def _true(self, q: np.ndarray) -> np.ndarray:
        """The true angles of a reading (or goal), stopped at the hard stops."""
        return np.clip(q - self._off, self._stop_lo, self._stop_hi)

    def _grip_shift(self, opening: float, sign: int) -> float:
        """An opening through the gripper horn's offset: ``sign`` +1 true to reported,
        -1 reported (or commanded) to true."""
        if not self._grip_off:
            return opening
        g = self.servo_map.gripper
        return g.ticks_to_opening(g.opening_to_ticks(opening) + sign * self._grip_off)

    def command_positions(self, q: np.ndarray) -> None:
        """Set new goal angles [rad]; each is clamped to its joint's limits."""
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != self._goal.shape:
            raise ValueError(
                f"expected {len(self.joint_names)} joint angles {self.joint_names}, got {q.shape}"
            )
        if not np.all(np.isfinite(q)):
            raise ValueError(f"non-finite joint command {q}")
        self._advance()
        self._check_can_move("commanding positions")
        # A Dynamixel takes integer goal ticks: the shaft can only be sent to the tick grid.
        goal = self._quantise(np.clip(q, self._lo, self._hi))
        # Rounding to a tick may cross a limit; the tick just inside it is used instead.
        tick = np.array([j.tick_rad for j in self.servo_map.joints])
        goal = np.where(goal > self._hi, goal - tick, goal)
        self._cmd = np.where(goal < self._lo, goal + tick, goal)
        self._goal = self._true(self._cmd)

    def set_gripper(self, opening: float) -> None:
        """Set the gripper's goal opening between the fingers [m] (clamped to its range).

        Raises:
            ValueError: ``opening`` is NaN (infinities clamp, as on the real arm).
        """
        if math.isnan(opening):
            raise ValueError(f"gripper opening must be a number, got {opening}")
        self._advance()
        self._check_can_move("moving the gripper")
        self._opening_cmd = float(np.clip(opening, 0.0, self.servo_map.gripper.max_opening))
        self._opening_goal = self._grip_shift(self._opening_cmd, -1)

    def _update_loads(self) -> None:
        """Loads from what each servo does now: joints from their motion (inertia and
        friction, as fractions of the torque limit), the gripper from its squeeze."""
        joint_load = 0.15 * self._acc / self._amax + 0.05 * self._ref_v / self._vmax
        if not self._enabled:
            joint_load = np.zeros_like(joint_load)
        loads = {j.id: float(v) for j, v in zip(self.servo_map.joints, joint_load, strict=True)}
        g = self.servo_map.gripper
        squeeze = 0.0
        held = self._grasp.held if self._grasp is not None else None
        if self._enabled and held is not None and self._opening_goal < self._opening:
            squeeze = min(1.0, STALL_LOAD_PER_M * (self._opening - self._opening_goal))
        elif self._gripper_moving():
            squeeze = 0.02 if self._opening_goal < self._opening else -0.02  # friction
        loads[g.id] = squeeze
        self._thermal.set_loads(self.clock.now(), loads)

    def status(self) -> ArmStatus:
        """Every servo now: position, temperature, load, alarms (reported, not raised)."""
        self._advance()
        self._update_loads()
        q = self._reading(self._q)
        g = self.servo_map.gripper
        positions = [*q, g.ticks_to_rad(g.opening_to_ticks(self._opening) + self._grip_off)]
        servos = [
            ServoStatus(
                servo_id=s.id,
                name=s.name,
                position=float(p),
                temperature_c=self._thermal.temperature(s.id),
                load=self._thermal.load(s.id),
                errors=self._alarms.get(s.id, ()),
                torque_enabled=self._enabled,
            )
            for s, p in zip(self.servo_map.servos, positions, strict=True)
        ]
        return ArmStatus(servos=servos, torque_enabled=self._enabled)

    def read_gripper(self) -> GripperState:
        """The gripper as its servo reads: opening [m] on the tick grid, squeeze load."""
        self._advance()
        self._update_loads()
        g = self.servo_map.gripper
        measured = g.ticks_to_opening(g.opening_to_ticks(self._opening) + self._grip_off)
        return GripperState(
            opening=float(measured),
            load=self._thermal.load(g.id),
            goal=self._opening_cmd,
            moving=self._gripper_moving(),
        )

    def is_moving(self) -> bool:
        """A joint or the gripper is still travelling towards its goal."""
        self._advance()
        tick = np.array([j.tick_rad for j in self.servo_map.joints])
        arm = bool(np.any(np.abs(self._goal - self._q) > 0.5 * tick) or np.any(self._ref_v))
        return arm or self._gripper_moving()

    def _gripper_moving(self) -> bool:
        return self._enabled and self._gripper_free_gap() > 1e-5

    def _gripper_free_gap(self) -> float:
        """How far the fingers can still travel towards their goal before they stop [m]."""
        gap = abs(self._opening_goal - self._opening)
        held = self._grasp.held if self._grasp is not None else None
        if held is not None and self._opening_goal < self._opening:
            gap = max(0.0, self._opening - max(self._opening_goal, held.side))
        return gap

    def move_to(self, q: JointVector, *, timeout: float = 10.0, tol: float = 0.01) -> JointVector:
        """Send ``q`` (clamped to the limits) and wait on the clock until the joints arrive
        (:func:`picker.interfaces.wait_until_arrived`: within ``tol``, inclusive, and
        nothing moving).

        Returns:
            the joint angles read on arrival [rad].

        Raises:
            MotionTimeoutError: a joint is still more than ``tol`` from its goal after
                ``timeout`` seconds (the arm keeps its goal).
            ServoAlarm: a servo alarm stopped the arm on the way.
        """
        self.command_positions(q)
        return wait_until_arrived(
            lambda: (self.read_positions(), self.is_moving()),
            self._cmd.copy(),
            self.joint_names,
            self.clock,
            timeout=timeout,
            tol=tol,
        )

    def stop(self) -> list[PickerError]:
        """Stop as the servo map's ``on_stop`` says: hold where the arm is, or torque off."""
        self._advance()
        if self.servo_map.on_stop == "disable":
            self._enabled = False
        else:
            self._hold()
        return []

    def _hold(self) -> None:
        self._goal = self._quantise(self._q)
        self._ref = self._q.copy()
        self._ref_v[:] = 0.0
        self._opening_goal = self._opening
        self._opening_cmd = self._grip_shift(self._opening, 1)

    def enable(self) -> None:
        """Torque on, holding where the shafts are (never a jump).

        Raises:
            ServoAlarm: a servo still reports an alarm (torque stays off).
        """
        self._advance()
        if self._alarms:
            raise ServoAlarm(self._alarms, {s.id: s.name for s in self.servo_map.servos})
        self._fault = None
        # Like the real driver's safe start: hold where the shaft is, never jump.
        self._goal = self._q.copy()
        self._ref = self._q.copy()
        self._ref_v[:] = 0.0
        self._opening_goal = self._opening
        self._opening_cmd = self._grip_shift(self._opening, 1)
        self._enabled = True

    def disable(self) -> None:
        self._advance()
        self._enabled = False

    def close(self) -> None:
        self.disable()

    # -- simulation -------------------------------------------------------------------------

    @property
    def q_true(self) -> np.ndarray:
        """Shaft angles without encoder quantisation (what the renderer uses)."""
        self._advance()
        return self._q.copy()

    @property
    def opening(self) -> float:
        self._advance()
        return self._opening

    @property
    def held_block(self) -> Block | None:
        self._advance()
        return self._grasp.held if self._grasp is not None else None

    @property
    def goal(self) -> np.ndarray:
        """The shafts' goal, in true angle [rad]."""
        return self._goal.copy()

    def T_world_frame(self, frame: str) -> np.ndarray:
        base = self.world.T_world_base if self.world is not None else np.eye(4)
        return base @ self.model.fk(self.q_true, frame)

    def set_state(self, q: np.ndarray) -> None:
        """Teleport the arm (for setting up a trial), at rest, goal = q."""
        self._advance()
        q = self._true(np.clip(np.asarray(q, dtype=float), self._lo, self._hi))
        self._q, self._ref, self._goal = q.copy(), q.copy(), q.copy()
        self._ref_v[:] = 0.0

    def _advance(self) -> None:
        t = self.clock.now()
        n = int(math.floor((t - self._t) / self.SUBSTEP + 1e-9))
        if n <= 0:
            return
        for _ in range(n):
            self._step(self.SUBSTEP)
        self._t += n * self.SUBSTEP

    def _step(self, dt: float) -> None:
        if self._enabled:
            e = self._goal - self._ref
            # Fastest speed that can still stop at the goal decelerating at a, in discrete
            # time (the continuous sqrt(2 a |e|) arrives too fast and stops with a jolt).
            a_dt = self._amax * dt
            v_stop = 0.5 * (np.sqrt(a_dt * a_dt + 8 * self._amax * np.abs(e)) - a_dt)
            v_des = np.sign(e) * np.minimum(self._vmax, v_stop)
            dv = np.clip(v_des - self._ref_v, -self._amax * dt, self._amax * dt)
            self._acc = dv / dt
            self._ref_v += dv
            step = self._ref_v * dt
            overshoot = np.abs(step) >= np.abs(e)
            self._ref = np.where(overshoot, self._goal, self._ref + step)
            self._ref_v = np.where(overshoot, 0.0, self._ref_v)
            self._q += (self._ref - self._q) * (dt / (self.tau + dt))
            self._step_gripper(dt)
        if self._grasp is not None and self._grasp.held is not None and not self._enabled:
            self._grasp.update(self.T_world_tool_fast(), self._opening, closing=True)

    def T_world_tool_fast(self) -> np.ndarray:
        base = self.world.T_world_base if self.world is not None else np.eye(4)
        return base @ self.model.fk(self._q, "tool")

    def _step_gripper(self, dt: float) -> None:
        d = self._opening_goal - self._opening
        o = self._opening + float(np.clip(d, -self._opening_speed * dt, self._opening_speed * dt))
        if self._grasp is not None:
            o = self._grasp.update(self.T_world_tool_fast(), o, closing=d < 0)
        self._opening = float(np.clip(o, 0.0, self.servo_map.gripper.max_opening))
