"""The simulated hardware's truth: how the built arm differs from its drawings.

A truth file (``sim/truths/*.toml``) perturbs what the simulator and the HIL emulator
simulate, never what the controller is told: the controller keeps the nominal servo map,
URDF camera mount and camera model (and whatever calibration it has done). Three parts:

- ``[servo.NAME]`` (or ``[servo.ID]``): ``offset_ticks``, the horn mounted that many ticks
  off (a servo reports Present Position = nominal ticks of its true angle + offset), and
  ``range_ticks``, the ends of its travel as the servo reports them there (hard stops);
- ``[camera]``: the lens as changes to the nominal model: ``fx_percent``, ``fy_percent``
  (relative), ``cx_px``, ``cy_px`` (shifts), ``dk1 dk2 dp1 dp2 dk3`` (added);
- ``[mount]``: the camera's place off its drawn one, in its own axes:
  ``translation_mm`` and ``rotation_deg`` (a rotation vector, axis times angle).

Every key is optional (0: as drawn). :func:`save_truth` writes one (a drawn one, to keep).
The pure functions at the end apply a truth to the project's own types:
:func:`true_servo_map`, :func:`horn_truth`, :func:`true_camera`, :func:`true_arm_model`.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from picker.camera import CameraModel
from picker.config import Int, Num, Pair, Seq, TableSchema, config_error, did_you_mean, load_toml
from picker.dynamixel.servo_map import GripperServo, JointServo, ServoMap
from picker.errors import ConfigError
from picker.fileio import atomic_write_text
from picker.geometry import make_T
from picker.kinematics import ArmModel

#: Ranges :func:`random_truth` draws from (uniformly): horn offsets [ticks], focal length
#: [%], principal point [px], k1 (added), mount translation [mm] and rotation [deg]
#: (magnitudes, in a uniformly drawn direction), how far past the nominal joint limits the
#: hard stops lie [rad].
RANDOM_OFFSET_TICKS = 120
RANDOM_FOCAL_PERCENT = 6.0
RANDOM_PRINCIPAL_PX = 8.0
RANDOM_K1 = 0.1
RANDOM_MOUNT_MM = 6.0
RANDOM_MOUNT_DEG = 4.0
RANDOM_STOP_BEYOND_RAD = (0.02, 0.10)

#: The camera frame the mount truth moves (the URDF's and the hand-eye's).
CAMERA_FRAME = "camera"


@dataclass(frozen=True)
class ServoTruth:
    """One servo as built.

    Attributes:
        key: the servo as the file names it: its name, or its bus ID in digits.
        offset_ticks: the horn's offset; Present Position = nominal ticks + this.
        range_ticks: the ends of travel, as the servo reports them there; None: the
            encoder's whole turn (no hard stop).
    """

    key: str
    offset_ticks: int = 0
    range_ticks: tuple[int, int] | None = None


@dataclass(frozen=True)
class CameraTruth:
    """The lens as changes to the nominal camera model (0: as nominal)."""

    fx_percent: float = 0.0
    fy_percent: float = 0.0
    cx_px: float = 0.0
    cy_px: float = 0.0
    dk1: float = 0.0
    dk2: float = 0.0
    dp1: float = 0.0
    dp2: float = 0.0
    dk3: float = 0.0


@dataclass(frozen=True)
class MountTruth:
    """The camera's place off its drawn one, in the camera frame's own axes."""

    translation_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def T_delta(self) -> np.ndarray:
        """``T_nominal_true`` (4x4, m): ``T_base_camera_true = T_base_camera @ T_delta``."""
        R, _ = cv2.Rodrigues(np.radians(np.asarray(self.rotation_deg, dtype=float)))
        return make_T(R, np.asarray(self.translation_mm, dtype=float) / 1000.0)


@dataclass(frozen=True)
class Truth:
    """How the simulated hardware differs from its nominal description.

    Attributes:
        path: the file it was read from ("random seed S" for a drawn one).
    """

    path: str
    servos: tuple[ServoTruth, ...] = ()
    camera: CameraTruth = field(default_factory=CameraTruth)
    mount: MountTruth = field(default_factory=MountTruth)


_TICK = Int(ge=0, le=4095)
_SERVO_SCHEMA = TableSchema(
    {
        "offset_ticks": Int(ge=-4095, le=4095, default=0),
        "range_ticks": Pair(_TICK, strict=True, names=("low", "high"), default=None),
    }
)
_CAMERA_SCHEMA = TableSchema(
    {
        "fx_percent": Num(gt=-50, lt=50, default=0.0),
        "fy_percent": Num(gt=-50, lt=50, default=0.0),
        "cx_px": Num(ge=-200, le=200, default=0.0),
        "cy_px": Num(ge=-200, le=200, default=0.0),
        **{k: Num(ge=-2, le=2, default=0.0) for k in ("dk1", "dk2", "dp1", "dp2", "dk3")},
    },
    default={},
)
_MOUNT_SCHEMA = TableSchema(
    {
        "translation_mm": Seq(Num(ge=-100, le=100), length=3, default=(0.0, 0.0, 0.0)),
        "rotation_deg": Seq(Num(ge=-45, le=45), length=3, default=(0.0, 0.0, 0.0)),
    },
    default={},
)

#: The truth file's declaration; each ``[servo.KEY]`` is checked against ``_SERVO_SCHEMA``
#: (the keys are the arm's servos, known only when the truth is applied).
TRUTH_SCHEMA = TableSchema(
    {
        "servo": TableSchema({}, open=True, default={}),
        "camera": _CAMERA_SCHEMA,
        "mount": _MOUNT_SCHEMA,
    }
)


def load_truth(path: str | Path) -> Truth:
    """Read and check a truth file (its servo keys are checked against an arm's servo map
    when it is applied: :func:`servo_truths`).

    Raises:
        ConfigError: naming the file, the key and the value.

    Example:
        >>> from picker.paths import data_path
        >>> load_truth(data_path("sim", "truths", "worn_arm.toml")).servos[0].key
        'waist'
    """
    path = Path(path)
    doc = load_toml(path, TRUTH_SCHEMA, "truth file")
    servos = []
    for key, raw in doc["servo"].items():
        t = _SERVO_SCHEMA.check(raw, path, f"servo.{key}")
        servos.append(ServoTruth(key, t["offset_ticks"], t["range_ticks"]))
    mount = doc["mount"]
    return Truth(
        path=str(path),
        servos=tuple(servos),
        camera=CameraTruth(**doc["camera"]),
        mount=MountTruth(tuple(mount["translation_mm"]), tuple(mount["rotation_deg"])),
    )


def _direction(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def random_truth(rng: np.random.Generator, servo_map: ServoMap, seed: int | None = None) -> Truth:
    """A truth drawn from the ``RANDOM_*`` ranges for the servos of ``servo_map``.

    Every servo gets an offset; every joint gets hard stops a little past its nominal
    limits (in true angle; reported through its offset). The same generator state gives
    the same truth.
    """
    servos = []
    for s in servo_map.servos:
        off = int(rng.integers(-RANDOM_OFFSET_TICKS, RANDOM_OFFSET_TICKS + 1))
        ends = None
        if not isinstance(s, GripperServo):
            lo, hi = s.limits_rad
            beyond = rng.uniform(*RANDOM_STOP_BEYOND_RAD, size=2)
            ticks = sorted((s.rad_to_ticks(lo - beyond[0]), s.rad_to_ticks(hi + beyond[1])))
            a, b = (min(max(t + off, 0), s.resolution - 1) for t in ticks)
            ends = (a, b)
        servos.append(ServoTruth(s.name, off, ends))
    f = rng.uniform(-RANDOM_FOCAL_PERCENT, RANDOM_FOCAL_PERCENT, size=2)
    c = rng.uniform(-RANDOM_PRINCIPAL_PX, RANDOM_PRINCIPAL_PX, size=2)
    k1 = rng.uniform(-RANDOM_K1, RANDOM_K1)
    t = _direction(rng) * rng.uniform(0, RANDOM_MOUNT_MM)
    r = _direction(rng) * rng.uniform(0, RANDOM_MOUNT_DEG)
    return Truth(
        path=f"random truth (seed {seed})" if seed is not None else "random truth",
        servos=tuple(servos),
        camera=CameraTruth(float(f[0]), float(f[1]), float(c[0]), float(c[1]), float(k1)),
        mount=MountTruth(
            (float(t[0]), float(t[1]), float(t[2])), (float(r[0]), float(r[1]), float(r[2]))
        ),
    )


def dumps_truth(truth: Truth) -> str:
    """TOML text of a truth (round-trips through :func:`load_truth`), e.g. to keep a drawn
    one beside the run it was drawn for."""
    lines = [f"# {truth.path}: the simulated hardware's truth (picker.sim.truth)", ""]
    for s in truth.servos:
        key = s.key if s.key.isidentifier() or s.key.isdigit() else json.dumps(s.key)
        lines += [f"[servo.{key}]", f"offset_ticks = {s.offset_ticks}"]
        if s.range_ticks is not None:
            lines.append(f"range_ticks = [{s.range_ticks[0]}, {s.range_ticks[1]}]")
        lines.append("")
    lines.append("[camera]")
    lines += [f"{k} = {v!r}" for k, v in asdict(truth.camera).items()]
    m = truth.mount
    lines += ["", "[mount]", f"translation_mm = {list(m.translation_mm)!r}"]
    lines += [f"rotation_deg = {list(m.rotation_deg)!r}", ""]
    return "\n".join(lines)


def save_truth(truth: Truth, path: str | Path) -> None:
    """Write :func:`dumps_truth` to ``path`` atomically."""
    atomic_write_text(path, dumps_truth(truth))


# -- applying a truth to the nominal description ---------------------------------------------


def servo_truths(truth: Truth, servo_map: ServoMap) -> dict[int, ServoTruth]:
    """The truth's servo entries by bus ID, checked against ``servo_map``.

    Raises:
        ConfigError: a key names no servo of the map (or one named twice), an offset moves
            the zero outside the encoder, or a hard stop leaves no room for the zero.
    """
    by_name = {s.name: s for s in servo_map.servos}
    by_id = {str(s.id): s for s in servo_map.servos}
    out: dict[int, ServoTruth] = {}
    for t in truth.servos:
        s = by_id.get(t.key) if t.key.isdigit() else by_name.get(t.key)
        key = f"servo.{t.key}"
        if s is None:
            what = "ID" if t.key.isdigit() else "name"
            known = sorted(by_id) if t.key.isdigit() else sorted(by_name)
            hint = "" if t.key.isdigit() else did_you_mean(t.key, known)
            raise config_error(
                truth.path,
                key,
                f"no servo with {what} {t.key!r} in {servo_map.path}{hint}; "
                f"known: {', '.join(known)}",
            )
        if s.id in out:
            raise config_error(truth.path, key, f"servo {s.name!r} (ID {s.id}) given twice")
        _check_servo_truth(truth.path, key, t, s)
        out[s.id] = t
    return out


def _check_servo_truth(path: str, key: str, t: ServoTruth, s: JointServo) -> None:
    res = s.resolution
    zero = s.zero_offset_ticks + t.offset_ticks
    if not 0 <= zero < res:
        raise config_error(
            path,
            f"{key}.offset_ticks",
            f"{t.offset_ticks} moves the zero ({s.zero_offset_ticks} ticks) to {zero}, "
            f"outside the encoder's 0..{res - 1}",
        )
    if t.range_ticks is not None:
        lo, hi = t.range_ticks
        if hi >= res:
            raise config_error(path, f"{key}.range_ticks", f"{hi} outside 0..{res - 1}")
        if not isinstance(s, GripperServo) and not lo <= zero <= hi:
            raise config_error(
                path,
                f"{key}.range_ticks",
                f"[{lo}, {hi}] does not contain the joint's zero (tick {zero} with the offset)",
            )


def true_servo_map(truth: Truth, servo_map: ServoMap) -> ServoMap:
    """The servo map of the arm as built: each zero (and the gripper's open and closed
    ticks) moved by its offset, so ``ticks_to_rad`` gives the true angle of what the servo
    reports. The travel ends are :func:`horn_truth`'s."""
    entries = servo_truths(truth, servo_map)

    def moved(s: JointServo) -> JointServo:
        off = entries[s.id].offset_ticks if s.id in entries else 0
        if isinstance(s, GripperServo):
            return replace(
                s,
                zero_offset_ticks=s.zero_offset_ticks + off,
                open_ticks=s.open_ticks + off,
                closed_ticks=s.closed_ticks + off,
            )
        return replace(s, zero_offset_ticks=s.zero_offset_ticks + off)

    gripper = moved(servo_map.gripper)
    assert isinstance(gripper, GripperServo)
    return replace(servo_map, joints=tuple(moved(j) for j in servo_map.joints), gripper=gripper)


@dataclass(frozen=True)
class HornTruth:
    """The servos as built, in the simulated arm's terms (joint order of the servo map).

    Attributes:
        offset_rad: reading minus true angle of each joint [rad].
        lower, upper: each joint's hard stops in true angle [rad] (+-inf: none).
        gripper_offset_ticks: the gripper servo's offset [ticks].
        travel_ticks: hard stops as the servos report them, by ID (for the emulator).
    """

    offset_rad: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    gripper_offset_ticks: int = 0
    travel_ticks: dict[int, tuple[int, int]] = field(default_factory=dict)


def horn_truth(truth: Truth, servo_map: ServoMap) -> HornTruth:
    """Offsets and hard stops of ``truth`` for the joints of ``servo_map``."""
    entries = servo_truths(truth, servo_map)
    true_map = true_servo_map(truth, servo_map)
    n = len(servo_map.joints)
    offset, lower, upper = np.zeros(n), np.full(n, -math.inf), np.full(n, math.inf)
    for i, (j, tj) in enumerate(zip(servo_map.joints, true_map.joints, strict=True)):
        e = entries.get(j.id)
        if e is None:
            continue
        offset[i] = j.direction * e.offset_ticks * j.tick_rad
        if e.range_ticks is not None:
            a, b = sorted(tj.ticks_to_rad(t) for t in e.range_ticks)
            lower[i], upper[i] = a, b
    g = entries.get(servo_map.gripper.id)
    travel = {i: e.range_ticks for i, e in entries.items() if e.range_ticks is not None}
    return HornTruth(offset, lower, upper, g.offset_ticks if g else 0, travel)


def true_camera(truth: Truth, camera: CameraModel) -> CameraModel:
    """The camera as built: ``camera`` with the truth's lens changes.

    Raises:
        ConfigError: the changed model is no valid camera (a principal point off the image).
    """
    c = truth.camera
    K = np.array(camera.K, dtype=float)
    K[0, 0] *= 1 + c.fx_percent / 100
    K[1, 1] *= 1 + c.fy_percent / 100
    K[0, 2] += c.cx_px
    K[1, 2] += c.cy_px
    dist = np.array(camera.dist, dtype=float)
    dist[:5] += (c.dk1, c.dk2, c.dp1, c.dp2, c.dk3)
    try:
        return CameraModel(K, dist, camera.width, camera.height)
    except ValueError as e:
        raise ConfigError(truth.path, f"the true camera is not valid: {e}", key="camera") from None


def true_arm_model(truth: Truth, model: ArmModel) -> ArmModel:
    """The arm as built: ``model`` with its camera frame moved by the mount truth."""
    m = truth.mount
    if not any(m.translation_mm) and not any(m.rotation_deg):
        return model
    return model.with_frame_offset(CAMERA_FRAME, m.T_delta)
