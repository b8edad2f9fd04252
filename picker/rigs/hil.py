"""Hardware in the loop: the real Dynamixel driver moves emulated servos, the simulated
camera renders what those servos do.

    DynamixelArm --(dynamixel-sdk, pyserial)--> pseudo-terminal --> ServoBusEmulator
        --(on_step: present ticks)--> joint angles --> FK --> SimCamera renders the world
        <--(obstacle: where the fingers meet a block)-- the grasp rules

The emulator runs in real time on its own thread, on the rig's wall clock; the rig turns
each motion step's present positions into joint angles and a gripper opening, and applies
the same grasp rules as the in-process simulated arm (:class:`picker.sim.grasp.Grasp`). The
fingers stall on a block as an MX-28's would: the rig tells the emulator, through the
gripper servo's obstacle hook, that closing stops at the block's side (the block between the
fingers, or the one held), so the gripper servo stops there and its present load rises
towards its torque limit, while an empty close runs to the closed position with no load.
Not modelled: gravity on the joints (their load is friction while they move, about 0 at
rest).

With a truth file (:mod:`picker.sim.truth`) the emulated side is the arm as built: the
emulated joints turn present ticks into true angles through the horns' offsets (a servo
reports the nominal ticks of its true angle plus its offset), the servos stall at their
hard stops, and the camera renders with the true lens from the true mount. The driver and
the controller keep the nominal servo map, arm model and camera.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from picker.camera import CameraModel
from picker.clock import WallClock
from picker.dynamixel.servo_map import ServoMap
from picker.hardware.arm import DynamixelArm
from picker.interfaces import JointVector
from picker.kinematics import ArmModel
from picker.poses import survey_configuration
from picker.rigs.drills import HilDrills
from picker.rigs.sim import load_rig_parts, true_parts
from picker.sim.camera import SimCamera
from picker.sim.grasp import Grasp
from picker.sim.scene import Scene
from picker.sim.servo_bus import ServoBusEmulator
from picker.sim.truth import Truth, true_servo_map
from picker.sim.world import TableDriver, World, make_world


@dataclass
class EmulatedJoints:
    """The simulated arm's state as the emulated servos report it (thread-safe).

    Attributes:
        servo_map: the servos as built (their true zeros: :func:`picker.sim.truth.true_servo_map`).
        model: the arm as built (its true camera mount).
    """

    servo_map: ServoMap
    model: ArmModel
    world: World
    grasp: Grasp
    lock: threading.Lock = field(default_factory=threading.Lock)
    q: np.ndarray = field(init=False)
    opening: float = field(init=False)
    _T_world_tool: np.ndarray | None = field(default=None, init=False)
    _last_gripper_ticks: int | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        self.q = np.zeros(len(self.servo_map.joints))
        self.opening = self.servo_map.gripper.max_opening

    def on_step(self, ticks: dict[int, int]) -> None:
        """Emulator callback: present positions (ticks by ID) after a motion step."""
        joints, g = self.servo_map.joints, self.servo_map.gripper
        q = np.array([j.ticks_to_rad(ticks[j.id]) for j in joints])
        gt = ticks[g.id]
        prev = self._last_gripper_ticks if self._last_gripper_ticks is not None else gt
        # ticks move towards closed_ticks while closing, whichever side that is
        closing = (gt - prev) * (g.closed_ticks - g.open_ticks) > 0
        self._last_gripper_ticks = gt
        T_world_tool = self.world.T_world_base @ self.model.fk(q, "tool")
        with self.lock:
            self.q = q
            self._T_world_tool = T_world_tool
            self.opening = self.grasp.update(T_world_tool, g.ticks_to_opening(gt), closing)

    def obstacle(self, servo_id: int, ticks: float) -> float | None:
        """Emulator hook for the gripper servo: where its fingers, on their way to
        ``ticks``, meet a block (the held one, or one between them), or None.

        The fingers stop at an opening of the block's side (the same rule as the sim arm's
        :meth:`picker.sim.grasp.Grasp.update`).
        """
        g = self.servo_map.gripper
        if servo_id != g.id:
            return None
        with self.lock:
            T_world_tool = self._T_world_tool
        if T_world_tool is None:
            return None
        block = self.grasp.held or self.grasp.between_fingers(T_world_tool)
        if block is None:
            return None
        stop = g.closed_ticks + block.side / g.max_opening * (g.open_ticks - g.closed_ticks)
        # Blocked only on the closed side of the block's faces.
        past = (ticks - stop) * (g.closed_ticks - g.open_ticks) > 0
        return stop if past else None

    def joint_angles(self) -> np.ndarray:
        """The joint angles the emulated servos are at [rad] (a copy)."""
        with self.lock:
            return self.q.copy()

    def release_held(self) -> None:
        """The held block falls from the fingers to the table (fault drill; nothing when
        the fingers are empty)."""
        with self.lock:
            if self.grasp.held is not None:
                self.grasp.release()

    def T_world_frame(self, frame: str) -> np.ndarray:
        with self.lock:
            q = self.q.copy()
        return self.world.T_world_base @ self.model.fk(q, frame)


@dataclass
class HilRig:
    """A :class:`picker.interfaces.Rig`: the real driver over a pty to the emulated bus.

    Attributes:
        clock: the wall clock everything here runs on (the emulator, the driver's
            timeouts, the camera's frame stamps).
        q_home: the survey pose the rig starts in [rad].
        model, camera_model: the controller's arm and camera models (the nominal ones
            unless given beliefs).
        emulator, joints, world: the emulated side, for tests and benchmarks (faults,
            ground truth; ``joints.model`` is the arm as built).
        truth: the truth file the emulated hardware was built to (None: the drawings).
    """

    scene: Scene
    world: World
    servo_map: ServoMap
    model: ArmModel
    emulator: ServoBusEmulator
    joints: EmulatedJoints
    arm: DynamixelArm
    camera: SimCamera
    clock: WallClock
    q_home: JointVector
    camera_model: CameraModel
    truth: Truth | None = None

    @property
    def q_survey(self) -> JointVector:
        """The survey pose (``q_home``), under the name the benchmarks use."""
        return self.q_home

    @property
    def drills(self) -> HilDrills:
        """Faults on the emulated bus, camera and grasp (:mod:`picker.rigs.drills`)."""
        return HilDrills(
            self.emulator, self.joints.release_held, self.camera, self.joints.joint_angles
        )

    def close(self) -> None:
        """Stop the arm (as its servo map's ``on_stop`` says), close the port and camera,
        stop the emulator; each step runs even if one before failed."""
        try:
            self.arm.close()
        finally:
            try:
                self.camera.close()
            finally:
                self.emulator.stop()

    def __enter__(self) -> HilRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_hil_rig(
    scene: str | Path | Scene | None = None,
    seed: int = 0,
    *,
    arm: str | ServoMap | None = None,
    camera: str | Path | CameraModel | None = None,
    drop: float = 0.0,
    corrupt: float = 0.0,
    latency_ms: float = 16.0,
    belief_model: ArmModel | None = None,
    belief_camera: CameraModel | None = None,
    truth: Truth | None = None,
) -> HilRig:
    """Start the emulated bus on a pty, open the real driver on it, arm in the survey pose.

    The emulated servos start at the survey pose's ticks, the gripper open; the driver is
    opened (ping and model check) and enabled (safe start), so the rig is ready for
    ``command_positions``. ``belief_model``, ``belief_camera`` and ``truth`` are as for
    :func:`picker.rigs.sim.make_rig`; everything is checked before the emulator starts.
    """
    scene, servo_map, model, camera = load_rig_parts(scene, arm, camera)
    horns, true_model, true_cam = true_parts(truth, servo_map, model, camera)
    built = true_servo_map(truth, servo_map) if truth is not None else servo_map
    world = make_world(scene, seed)
    q_home = survey_configuration(model, world.T_world_base)
    # The servos read the survey pose (the nominal ticks): the arm is wherever that is.
    ticks = {j.id: j.rad_to_ticks(q) for j, q in zip(servo_map.joints, q_home, strict=True)}
    g = servo_map.gripper
    ticks[g.id] = built.gripper.opening_to_ticks(g.max_opening)
    travel = horns.travel_ticks if horns is not None else {}
    for sid, (lo, hi) in travel.items():
        ticks[sid] = min(max(ticks[sid], lo), hi)
    joints = EmulatedJoints(built, true_model, world, Grasp(world))
    clock = WallClock()
    emulator = ServoBusEmulator(
        servo_map, initial_ticks=ticks, drop=drop, corrupt=corrupt, seed=seed, clock=clock
    )
    table = TableDriver(world, clock)  # the wall clock has no subscribers: stepped here

    def on_step(ticks: dict[int, int]) -> None:
        table.advance()
        joints.on_step(ticks)

    emulator.on_step = on_step
    emulator.set_obstacle(g.id, joints.obstacle)
    for sid, ends in travel.items():
        emulator.set_travel(sid, ends)
    emulator.start()
    try:
        emulator.step(0.0)  # publish the initial pose before anyone looks
        driver = DynamixelArm(servo_map, port=emulator.port, latency_ms=latency_ms, clock=clock)
        driver.open()
        driver.enable()
    except BaseException:
        emulator.stop()
        raise

    def camera_pose() -> np.ndarray:  # each frame shows the table where it has carried
        table.advance()
        return joints.T_world_frame("camera")

    cam = SimCamera(true_cam, world, camera_pose, clock, seed=seed)
    return HilRig(
        scene, world, servo_map, belief_model or model, emulator, joints, driver, cam, clock,
        q_home, belief_camera or camera, truth,
    )  # fmt: skip
