"""``bench align --miscalibrate F``: the simulated hardware built off the controller's
calibration by a stated amount.

The miscalibration is a :class:`~picker.sim.truth.Truth` the simulated rig is built to
(:func:`picker.rigs.sim.make_rig`'s ``truth``); the controller keeps the nominal camera
model, camera mount and servo zeros, as a controller whose calibration is off would. Per
trial, with signs and directions drawn at random (a stream of their own, so the world and
the noise are those of the same seed without it):

- focal length: the true ``fx`` and ``fy`` are the nominal ones times ``1 + s F`` (one
  sign ``s = +-1`` for both: calibration pins the aspect ratio far better than the focal
  length);
- distortion: the true ``k1`` and ``k2`` are the nominal ones times ``1 + s' F`` (a sign
  of their own; both together, as a calibration trades them);
- camera mount: translated ``F * 10 mm`` and rotated ``F * 10 deg`` (those magnitudes, each
  in a uniformly drawn direction of the camera frame);
- joint zeros: each joint's servo horn ``F * 10 deg`` off (rounded to whole encoder ticks),
  a random sign per joint, so each reading is that far from the true angle.

At ``F = 0.2``: focal length 20 %, k1/k2 20 %, 2 mm and 2 deg of mount, 2 deg per joint.
The default bench (no ``--miscalibrate``) perturbs the controller's models instead, by up
to 3 % / 3 mm / 2 deg (:data:`picker.bench.trials.BENCH_PERTURBATION`).

Example:
    >>> m = Miscalibration(0.2)
    >>> m.as_dict()["mount_mm"], m.as_dict()["joint_zero_deg"]
    (2.0, 2.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from picker.camera import CameraModel
from picker.dynamixel.servo_map import ServoMap
from picker.sim.truth import CameraTruth, MountTruth, ServoTruth, Truth

__all__ = ["MISCALIBRATE_HELP", "Miscalibration", "miscalibration_rng"]

MOUNT_MM_PER_F = 10.0  # camera mount translation [mm] per unit F
MOUNT_DEG_PER_F = 10.0  # camera mount rotation [deg] per unit F
JOINT_ZERO_DEG_PER_F = 10.0  # each joint's zero [deg] per unit F

#: Mixed into a trial's seed for the miscalibration's draws.
_STREAM = 0x3C41

#: For ``--help``.
MISCALIBRATE_HELP = (
    "build the simulated hardware off the controller's calibration by F (in place of the "
    "default 3 %%/3 mm/2 deg perturbation): fx, fy times 1 +- F (one random sign), k1, k2 "
    f"times 1 +- F (another), the camera mount {MOUNT_MM_PER_F:g}*F mm and "
    f"{MOUNT_DEG_PER_F:g}*F deg in random directions, each joint's zero "
    f"{JOINT_ZERO_DEG_PER_F:g}*F deg (random sign, whole ticks)"
)


def miscalibration_rng(seed: int) -> np.random.Generator:
    """The draws of trial ``seed``'s miscalibration (a stream of its own)."""
    return np.random.default_rng([seed, _STREAM])


def _direction(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class Miscalibration:
    """How far the hardware is from the controller's calibration (module docstring).

    Attributes:
        fraction: F, the relative error of focal length and distortion (0 <= F < 1).
    """

    fraction: float

    def __post_init__(self) -> None:
        if not 0 <= self.fraction < 1:
            raise ValueError(f"miscalibration F must be in [0, 1), got {self.fraction}")

    def as_dict(self) -> dict[str, float | str]:
        """The magnitudes, for the bench's JSON (``miscalibration``)."""
        F = self.fraction
        return {
            "F": F,
            "focal_relative": F,
            "distortion_k1_k2_relative": F,
            "mount_mm": round(MOUNT_MM_PER_F * F, 6),
            "mount_deg": round(MOUNT_DEG_PER_F * F, 6),
            "joint_zero_deg": round(JOINT_ZERO_DEG_PER_F * F, 6),
            "signs_and_directions": "random per trial",
        }

    def truth(self, servo_map: ServoMap, camera: CameraModel, rng: np.random.Generator) -> Truth:
        """The hardware as built: a truth off the nominal ``servo_map`` and ``camera``."""
        F = self.fraction
        s_focal, s_dist = rng.choice([-1.0, 1.0], size=2)
        pct = float(100.0 * s_focal * F)
        k1, k2 = (float(s_dist * F * c) for c in camera.dist[:2])
        t = _direction(rng) * MOUNT_MM_PER_F * F
        r = _direction(rng) * MOUNT_DEG_PER_F * F
        servos = []
        for j in servo_map.joints:
            ticks = round(math.radians(JOINT_ZERO_DEG_PER_F * F) / j.tick_rad)
            servos.append(ServoTruth(j.name, int(rng.choice([-1, 1])) * ticks))
        return Truth(
            path=f"bench miscalibration F={F:g}",
            servos=tuple(servos),
            camera=CameraTruth(fx_percent=pct, fy_percent=pct, dk1=k1, dk2=k2),
            mount=MountTruth(
                (float(t[0]), float(t[1]), float(t[2])), (float(r[0]), float(r[1]), float(r[2]))
            ),
        )
