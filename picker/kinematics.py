"""Arm kinematics on pinocchio: forward kinematics, frame Jacobians, damped-least-squares IK.

The model is built from the arm's URDF. Joints that are not arm joints (the gripper) are
locked at their neutral value, so ``q`` holds only the arm joints, in URDF order.
Poses are 4x4 ``T_base_frame`` (base = the URDF root link).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from picker.arrays import F64
from picker.errors import ConfigError, UnreachableError

_REFERENCE = {
    "local": pin.ReferenceFrame.LOCAL,
    "world": pin.ReferenceFrame.WORLD,
    "local_world_aligned": pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
}


class ArmModel:
    """Kinematic model of an arm.

    Args:
        urdf: path of the URDF file.
        arm_joints: names of the actuated arm joints; every other movable joint is locked
            at its neutral value. ``None`` keeps the revolute joints and locks the rest.

    Example:
        >>> arm = ArmModel(data_path("hardware", "arm4.urdf"))
        >>> T = arm.fk(np.zeros(arm.nq), "camera")
    """

    def __init__(self, urdf: str | Path, arm_joints: Sequence[str] | None = None) -> None:
        urdf = Path(urdf)
        if not urdf.is_file():
            raise ConfigError(urdf, "URDF file not found")
        try:
            full = pin.buildModelFromUrdf(str(urdf))
        except (RuntimeError, ValueError) as e:
            raise ConfigError(urdf, f"pinocchio cannot parse the URDF: {e}") from None
        movable = [full.names[i] for i in range(1, full.njoints)]
        if arm_joints is None:
            arm_joints = [
                n for n in movable if full.joints[full.getJointId(n)].shortname() != "JointModelPY"
            ]
        missing = [n for n in arm_joints if n not in movable]
        if missing:
            raise ConfigError(urdf, f"joints {missing} not in the URDF (it has {movable})")
        lock = [full.getJointId(n) for n in movable if n not in arm_joints]
        self.urdf = urdf
        #: movable joints held at neutral (the gripper): frames below them move with them
        self.locked_joints: frozenset[str] = frozenset(n for n in movable if n not in arm_joints)
        self.model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
        self.data = self.model.createData()
        self.joint_names: tuple[str, ...] = tuple(
            self.model.names[i] for i in range(1, self.model.njoints)
        )
        if list(self.joint_names) != list(arm_joints):
            # Keep the caller's order meaningful: q follows the URDF's kinematic order.
            order = [n for n in self.joint_names if n in arm_joints]
            if order != list(arm_joints):
                raise ConfigError(
                    urdf,
                    f"arm joints {list(arm_joints)} are not in the URDF's kinematic order {order}",
                )
        self.lower: F64 = self.model.lowerPositionLimit.copy()
        self.upper: F64 = self.model.upperPositionLimit.copy()

    def with_frame_offset(self, frame: str, T_delta: ArrayLike) -> ArmModel:
        """A copy whose ``frame`` is moved by ``T_delta`` (in the frame's own axes).

        For a controller whose belief about a mounting (e.g. the camera's) is off from the
        truth: ``T_base_frame' = T_base_frame @ T_delta``.
        """
        fid = self._frame_id(frame)
        other = object.__new__(ArmModel)
        other.__dict__.update(self.__dict__)
        other.model = self.model.copy()
        f = other.model.frames[fid]
        f.placement = f.placement * pin.SE3(np.asarray(T_delta, dtype=float))
        other.model.frames[fid] = f
        other.data = other.model.createData()
        return other

    def mount_parent(self, frame: str) -> str:
        """The link a fixed frame hangs from in the URDF (the camera's: ``wrist_link``).

        The walk goes up through fixed joints to the first link; that link must be moved
        by the arm's joints only, so that ``T_base_frame`` follows from ``q``.

        Raises:
            ConfigError: ``frame`` is not a fixed frame on the arm's chain to the flange: an
                arm link or joint itself, a frame below a locked joint (the gripper's, which
                moves on its own), or one with no link above it (the root).
        """
        fid = self._frame_id(frame)
        frames = self.model.frames

        def refuse(why: str) -> ConfigError:
            return ConfigError(
                self.urdf,
                f"frame {frame!r} is not a fixed frame on the arm's chain to the flange: {why} "
                "(a camera mount's frame hangs through fixed joints from an arm link, "
                "like 'camera')",
            )

        if frame in self.locked_joints:
            raise refuse(f"{frame!r} is the locked joint of a part that moves on its own")
        seen = {fid}
        pid = frames[fid].parentFrame
        # Bounded by the set of frames seen: pinocchio's reduced model gives a locked
        # joint's frame itself as its parent, which an unguarded walk follows forever.
        while pid not in seen and pid != 0:
            p = frames[pid]
            if p.name in self.locked_joints:
                raise refuse(f"it hangs below the locked joint {p.name!r}, which moves")
            if p.type == pin.FrameType.JOINT:
                raise refuse(f"it is a link the joint {p.name!r} moves")
            if p.type == pin.FrameType.BODY:
                return p.name
            seen.add(pid)
            pid = p.parentFrame
        raise refuse("no link above it")

    @property
    def has_wrist_roll(self) -> bool:
        """The arm's last joint turns the tool about its approach axis (arm5's wrist roll),
        so the jaw's yaw is a joint of its own; without one (arm4) the waist sets it.

        Read from the geometry: the last column of the tool's local Jacobian is a pure
        rotation about the tool's z (|w . z| = 1) at every q, so q = 0 tells.
        """
        if not self.has_frame("tool") or self.nq == 0:
            return False
        w = self.jacobian(np.zeros(self.nq), "tool", "local")[3:, -1]
        return bool(abs(w[2]) > 1.0 - 1e-9)

    def with_mount(self, frame: str, T_parent_frame: ArrayLike) -> ArmModel:
        """A copy with ``frame`` fixed at ``T_parent_frame`` in its :meth:`mount_parent` link.

        For a calibrated camera mount (``picker calibrate hand-eye``) in place of the URDF's
        nominal one; the URDF keeps the design value.
        """
        parent = self.model.frames[self._frame_id(self.mount_parent(frame))].placement
        T = np.asarray(T_parent_frame, dtype=float)
        T_now = (parent.inverse() * self.model.frames[self._frame_id(frame)].placement).homogeneous
        return self.with_frame_offset(frame, np.linalg.inv(T_now) @ T)

    @property
    def nq(self) -> int:
        return self.model.nq

    def has_frame(self, frame: str) -> bool:
        return self.model.existFrame(frame)

    def _frame_id(self, frame: str) -> int:
        if not self.model.existFrame(frame):
            names = sorted({f.name for f in self.model.frames})
            raise KeyError(f"{self.urdf.name} has no frame {frame!r}; frames: {names}")
        return self.model.getFrameId(frame)

    def _check_q(self, q: ArrayLike) -> F64:
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (self.nq,):
            raise ValueError(f"q must have {self.nq} entries {self.joint_names}, got {q.shape}")
        return q

    def fk(self, q: ArrayLike, frame: str) -> F64:
        """Pose ``T_base_frame`` (4x4) of a frame at configuration q."""
        fid = self._frame_id(frame)
        pin.framesForwardKinematics(self.model, self.data, self._check_q(q))
        return self.data.oMf[fid].homogeneous.copy()

    def fk_all(self, q: ArrayLike, frames: Sequence[str]) -> dict[str, F64]:
        """Poses of several frames, one kinematics pass."""
        ids = [self._frame_id(f) for f in frames]
        pin.framesForwardKinematics(self.model, self.data, self._check_q(q))
        return {f: self.data.oMf[i].homogeneous.copy() for f, i in zip(frames, ids, strict=True)}

    def joint_poses(self, q: ArrayLike) -> dict[str, F64]:
        """Pose ``T_base_joint`` (4x4) of every joint frame, for drawing the arm."""
        pin.forwardKinematics(self.model, self.data, self._check_q(q))
        return {
            n: self.data.oMi[i].homogeneous.copy() for i, n in enumerate(self.model.names) if i > 0
        }

    def jacobian(self, q: ArrayLike, frame: str, reference: str = "local") -> F64:
        """Frame Jacobian (6 x nq) mapping q_dot to the frame's twist (v, w).

        ``reference="local"`` gives the twist expressed in the frame itself (``eJ_e`` in
        visual-servoing notation); ``"local_world_aligned"`` expresses it in base axes.
        """
        fid = self._frame_id(frame)
        q = self._check_q(q)
        return pin.computeFrameJacobian(self.model, self.data, q, fid, _REFERENCE[reference]).copy()

    def within_limits(self, q: ArrayLike, tol: float = 1e-9) -> bool:
        q = self._check_q(q)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def clamp(self, q: ArrayLike) -> F64:
        return np.clip(self._check_q(q), self.lower, self.upper)

    def ik(
        self,
        T_target: ArrayLike,
        frame: str,
        q0: ArrayLike | None = None,
        *,
        mask: Sequence[bool] = (True, True, True, True, True, True),
        tol: float = 1e-5,
        max_iter: int = 300,
        damping: float = 1e-3,
        restarts: int = 8,
        seed: int = 0,
    ) -> F64:
        """Damped-least-squares inverse kinematics that stays within joint limits.

        The error is the twist ``log6(T_frame^-1 T_target)`` in the frame's local axes; ``mask``
        picks which of its six components (vx, vy, vz, wx, wy, wz) must vanish, so an arm with
        fewer than six joints can be asked only what it can do (e.g. position plus pointing
        the optical axis down, leaving rotation about it free: ``mask=(1,1,1,1,1,0)``).

        Each step is ``dq = J^T (J J^T + damping I)^-1 e`` on the masked rows, then q is
        clamped to the limits. When the start fails, deterministic random restarts are tried.

        Raises:
            UnreachableError: the masked error stays above ``tol`` (norm; m and rad) from
                every start. It carries the best residual and configuration.
        """
        fid = self._frame_id(frame)
        M_target = pin.SE3(np.asarray(T_target, dtype=float))
        rows = np.flatnonzero(np.asarray(mask, dtype=bool))
        if rows.size == 0:
            raise ValueError("IK mask selects no error component")
        rng = np.random.default_rng(seed)
        mid = 0.5 * (self.lower + self.upper)
        starts = [self.clamp(q0), mid] if q0 is not None else [mid]
        starts += [rng.uniform(self.lower, self.upper) for _ in range(restarts)]
        best_q, best_r = starts[0], np.inf
        for q in starts:
            q = q.copy()
            r = np.inf
            for _ in range(max_iter):
                pin.framesForwardKinematics(self.model, self.data, q)
                e = pin.log6(self.data.oMf[fid].actInv(M_target)).vector[rows]
                r = float(np.linalg.norm(e))
                if r < tol:
                    return q
                J = pin.computeFrameJacobian(
                    self.model, self.data, q, fid, pin.ReferenceFrame.LOCAL
                )
                # log6 error is a local twist; its Jacobian is approximately the local frame
                # Jacobian near convergence, which is all DLS needs.
                Jm = J[rows]
                dq = Jm.T @ np.linalg.solve(Jm @ Jm.T + damping * np.eye(rows.size), e)
                step = np.linalg.norm(dq)
                if step > 0.5:  # trust region: keeps DLS from leaping across the workspace
                    dq *= 0.5 / step
                q = np.clip(q + dq, self.lower, self.upper)
            if r < best_r:
                best_q, best_r = q, r
        raise UnreachableError(
            f"IK for frame {frame!r} did not converge: residual {best_r:.3g} > tol {tol:g} "
            f"(target outside the reachable workspace or joint limits?)",
            residual=best_r,
            q=best_q,
        )
