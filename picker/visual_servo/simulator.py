"""Free-flying 6-DOF camera simulator, like ViSP's ``vpSimulatorCamera`` and the IBVS class
of Corke's machine-vision toolbox: no arm, the camera follows the commanded twist exactly.

Each control step moves the target to its place at t (:class:`~picker.visual_servo.
target_motion.TargetMotion`; still by default), measures the scene points through the camera
model (project to distorted pixels, then back to normalized features as the real pipeline
does), asks the law (any :class:`~picker.visual_servo.servo_law.ServoLaw`: the scenario's
``[law] name`` or one given) for the twist, saturated, and moves the camera by the exact
exponential map over dt::

    T_world_camera <- T_world_camera @ exp(v dt)      (v in the camera frame)

The law's measured velocity is the twist applied over the last period (the camera follows it
exactly). With a still target the run stops at the stop threshold; a moving one is tracked
for ``max_steps`` (``converged`` then says the last error was within the threshold).

Example:
    >>> from picker.paths import data_path
    >>> sim = ServoSimulation(load_scenario(data_path("sim", "scenarios", "square.toml")))
    >>> sim.run().converged
    True
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from picker.arrays import F64
from picker.errors import PickerError
from picker.geometry import exp_twist, inv_T, theta_u, transform_points
from picker.visual_servo.features import PointFeatures
from picker.visual_servo.law_registry import make_law
from picker.visual_servo.scenario import Scenario, load_scenario, square_side
from picker.visual_servo.servo_law import CameraActuation, LawSettings, ServoLaw

__all__ = ["FreeFlyingCamera", "ServoSimulation", "Step", "Summary", "load_scenario"]


class FreeFlyingCamera:
    """A camera that moves with any commanded twist (ViSP's ``vpSimulatorCamera``).

    Args:
        T_world_camera: 4x4 start pose.
    """

    def __init__(self, T_world_camera: ArrayLike) -> None:
        self.T_world_camera: F64 = np.array(T_world_camera, dtype=np.float64)

    def apply(self, v: ArrayLike, dt: float) -> F64:
        """Hold the camera-frame twist v (6,) [m/s, rad/s] for dt [s]; returns the new pose."""
        v = np.asarray(v, dtype=np.float64).reshape(6)
        self.T_world_camera = self.T_world_camera @ exp_twist(v * dt)
        return self.T_world_camera

    def points_in_camera(self, P_world: ArrayLike) -> F64:
        """World points (N x 3) in the camera frame."""
        return transform_points(inv_T(self.T_world_camera), P_world)


@dataclass(frozen=True, eq=False)
class Step:
    """One control step: what was measured at time t and the twist then applied over dt.

    Attributes:
        step: index, from 0.
        t: time of the measurement [s].
        v: (6,) applied (saturated) camera twist (v, w) [m/s, rad/s].
        error_norm: ``||s - s*||`` at t, in the units of K (pixels; normalized if K = I).
        uv_px: N x 2 measured pixels.
        T_world_camera: 4x4 pose at t.
    """

    step: int
    t: float
    v: F64
    error_norm: float
    uv_px: F64
    T_world_camera: F64

    def to_json(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "t": round(self.t, 9),
            "v": [float(x) for x in self.v],
            "error_norm": float(self.error_norm),
        }


@dataclass(frozen=True, eq=False)
class Summary:
    """The outcome of a run.

    Attributes:
        converged: ``error_norm <= stop.error_norm`` was reached.
        steps: control steps applied.
        t: simulated time at the end [s].
        error_norm: final ``||s - s*||`` (units of K).
        reason: ``converged``, ``max_steps`` or ``point_behind_camera`` /
            ``point_outside_lens`` (the features became meaningless).
        left_image: some point left the image on the way (the simulated camera still sees
            it; a real one would have lost it).
        translation_error: final distance to the desired camera position [m], moved with
            the target (None when the scenario gives desired pixels, not a pose).
        rotation_error: final angle to the desired orientation [rad] (likewise).
        T_world_camera: 4x4 final pose.
    """

    converged: bool
    steps: int
    t: float
    error_norm: float
    reason: str
    left_image: bool
    translation_error: float | None
    rotation_error: float | None
    T_world_camera: F64 = field(repr=False)

    def to_json(self) -> dict[str, Any]:
        return {
            "converged": self.converged,
            "steps": self.steps,
            "t": round(self.t, 9),
            "error_norm": float(self.error_norm),
            "reason": self.reason,
            "left_image": self.left_image,
            "translation_error": self.translation_error,
            "rotation_error": self.rotation_error,
        }


def scenario_law(scenario: Scenario, name: str | None = None) -> ServoLaw:
    """The law ``name`` (default: the scenario's ``[law] name``) with the scenario's settings
    (pixel thresholds converted with its focal length fx), on a free camera."""
    sc = scenario
    fx = float(sc.camera.K[0, 0])
    settings = LawSettings(
        gain=sc.gain, interaction=sc.interaction, square_side=square_side(sc.points_world),
        ki=sc.ki, integral_on_below=sc.integral_on_px / fx, kalman_accel=sc.kalman_accel,
        kalman_meas=sc.kalman_meas_px / fx, broyden_alpha=sc.broyden_alpha,
        broyden_probe=sc.broyden_probe,
    )  # fmt: skip
    name = name or sc.law
    try:
        return make_law(name, settings, CameraActuation(sc.dt, sc.max_linear, sc.max_angular))
    except ValueError as e:  # e.g. pbvs on a scene that is not a square
        raise PickerError(f"{sc.path}: law {name!r}: {e}") from None


class ServoSimulation:
    """Runs a scenario's law (or ``law``: a name or a law object) on a :class:`FreeFlyingCamera`.

    ``measure`` maps the true pixels (N x 2) to what the law sees (e.g. adds noise); the
    errors recorded and the stop rule stay on the true pixels.

    Iterate :meth:`steps` for the trajectory (then read :attr:`summary`), or call :meth:`run`.
    """

    def __init__(
        self,
        scenario: Scenario,
        law: str | ServoLaw | None = None,
        measure: Callable[[F64], F64] | None = None,
    ) -> None:
        self.scenario = scenario
        self.camera = FreeFlyingCamera(scenario.T_world_camera_start)
        self.desired = PointFeatures.from_pixels(
            scenario.camera, scenario.desired_px, scenario.Z_desired
        )
        self.law = law if isinstance(law, ServoLaw) else scenario_law(scenario, law)
        self.measure = measure
        self.summary: Summary | None = None

    def _depths(self, P_c: F64) -> F64:
        sc = self.scenario
        if sc.depth == "true":
            return P_c[:, 2]
        if sc.depth == "desired":
            assert sc.Z_desired is not None  # load_scenario guarantees it
            return sc.Z_desired
        assert sc.Z_fixed is not None
        return np.full(P_c.shape[0], sc.Z_fixed)

    def steps(self) -> Generator[Step, None, Summary]:
        """Run the loop, yielding each step; sets and returns :attr:`summary` at the end."""
        sc = self.scenario
        cam = sc.camera
        tracking = sc.target.moving
        self.law.reset(self.desired)
        v = np.zeros(6)
        left_image = False
        reason = "max_steps"
        k = 0
        err = float("nan")
        while True:
            P_w = sc.target.points(sc.points_world, k * sc.dt) if tracking else sc.points_world
            P_c = self.camera.points_in_camera(P_w)
            if not np.all(P_c[:, 2] > 0):
                reason = "point_behind_camera"
                break
            uv = cam.project(P_c)
            if not np.all(np.isfinite(uv)):
                reason = "point_outside_lens"
                break
            left_image |= not bool(np.all(cam.in_image(uv)))
            err = float(np.linalg.norm(uv - sc.desired_px))
            if err <= sc.stop_error_norm and not tracking:
                reason = "converged"
                break
            if k >= sc.max_steps:
                break
            seen = uv if self.measure is None else self.measure(uv)
            current = PointFeatures.from_pixels(cam, seen, self._depths(P_c))
            v = self.law.command(current, np.zeros(0), v)
            yield Step(k, k * sc.dt, v, err, uv, self.camera.T_world_camera.copy())
            self.camera.apply(v, sc.dt)
            k += 1
        converged = reason == "converged" or (tracking and err <= sc.stop_error_norm)
        self.summary = self._summarize(converged, k, err, reason, left_image)
        return self.summary

    def run(self) -> Summary:
        """Run to the end and return the summary."""
        for _ in self.steps():
            pass
        assert self.summary is not None
        return self.summary

    def _summarize(
        self, converged: bool, k: int, err: float, reason: str, left_image: bool
    ) -> Summary:
        sc = self.scenario
        T = self.camera.T_world_camera.copy()
        t_err = r_err = None
        if sc.T_world_camera_desired is not None:  # where the target has taken it by now
            D = inv_T(sc.target.transform(k * sc.dt) @ sc.T_world_camera_desired) @ T
            t_err = float(np.linalg.norm(D[:3, 3]))
            r_err = float(np.linalg.norm(theta_u(D[:3, :3])))
        return Summary(converged, k, k * sc.dt, err, reason, left_image, t_err, r_err, T)
