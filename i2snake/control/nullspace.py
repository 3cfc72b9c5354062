"""The iiwa's IK step (DLS + null space + limits, Eq. 15) and collision prevention (Eq. 16).

:class:`ArmIK` is the pre-RCM chain's solver of the dual-step IK and the solver of the
collision-prevention mode: one call is one iteration of

    dq = J^λ · gain·Δx(T_target, T(q))  +  (I − J⁺J) dq0

on a 6-D pose task of one arm frame (by default ``snake_base``), with the arm's position and
velocity limits (:func:`i2snake.control.dls.limited_increment`).  Closing the loop on a stored
target (not integrating velocities) is what keeps null-space motion from drifting.

:class:`CollisionPrevention` is the paper's mode: a handle force drives one joint (joint 3)
through ``q̇₃ = k T_fm F_ext`` (Eq. 16), projected into the null space of the end-effector
task while the end effector is held on the pose frozen when the mode started.
:func:`immobile_joints` names the joints the projector cannot move (the paper's joint-4
observation: on the iiwa, self-motion turns the elbow about the shoulder–wrist line, so
joint 4 never moves).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from i2snake.control import _kernels as K
from i2snake.control.dls import DlsParams, null_space_projector, pose_error
from i2snake.errors import InvalidInput, NameNotFound
from i2snake.model.iiwa import ArmModel
from i2snake.model.views import frame_pose_view

_LWA = pin.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class IkResult:
    """Result of an iterate-to-tolerance solve."""

    q: np.ndarray
    converged: bool
    iterations: int
    position_error_m: float
    orientation_error_rad: float


class ArmIK:
    """One DLS + null-space + limits iteration of the iiwa on a frame's pose (Eq. 15).

    Args:
        arm: The arm model (its pinocchio model is shared; this object has its own data).
        frame: The controlled frame (``snake_base`` for the dual-step IK; any arm frame).
        params: Damping parameters.
        dt: Control period [s]: each iteration moves a joint at most ``velocity_limit · dt``;
            ``None`` applies no velocity limit (pure IK).

    Poses are in the arm base frame (``lbr_iiwa_link_0``).
    """

    def __init__(
        self,
        arm: ArmModel,
        frame: str = "snake_base",
        params: DlsParams | None = None,
        dt: float | None = None,
    ) -> None:
        self.arm = arm
        self.model = arm.model
        self.data = arm.model.createData()
        self._oMf = self.data.oMf  # (a view of the data's frame placements, fetched once)
        self.frame = frame
        self.fid = arm.frame_id(frame)
        # [R | p] of the frame, live in self.data (None: build the 4×4 every call)
        self._pose = frame_pose_view(self.data, self.fid)
        self.params = params or DlsParams()
        self.dt = dt
        self._p = self.params.vector()
        self._cfg = np.empty((4, 7))
        self._cfg[K.CFG_LOWER] = arm.lower
        self._cfg[K.CFG_UPPER] = arm.upper
        self._cfg[K.CFG_DQ_MAX] = np.inf if dt is None else arm.velocity_limit * dt
        self._cfg[K.CFG_WEIGHT] = 1.0
        self._zero = np.zeros(7)
        self.last_manipulability = float("nan")

    def __getstate__(self) -> dict:
        # the views alias this object's pinocchio data: a copy gets views of its own data
        return {k: v for k, v in self.__dict__.items() if k not in ("_oMf", "_pose")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._oMf = self.data.oMf
        self._pose = frame_pose_view(self.data, self.fid)

    def _q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (7,):
            raise InvalidInput(f"expected 7 arm joint values [rad], got shape {q.shape}")
        return q

    def step(
        self, q: np.ndarray, T_target: np.ndarray, dq0: np.ndarray | None = None
    ) -> np.ndarray:
        """One iteration: the new joint positions [rad] (7).

        Args:
            q: Current joint positions [rad].
            T_target: Target pose of ``frame`` in the arm base frame (4×4).
            dq0: Desired joint increment for the null space this iteration (``q̇0·dt``) [rad].

        Non-finite input raises :class:`InvalidInput`.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (7,):
            raise InvalidInput(f"expected 7 arm joint values [rad], got shape {q.shape}")
        T_target = np.asarray(T_target, dtype=float)
        if T_target.shape != (4, 4):
            raise InvalidInput(f"expected a 4×4 target pose, got shape {T_target.shape}")
        if dq0 is None:
            dq0 = self._zero
        else:
            dq0 = np.asarray(dq0, dtype=float)
            if dq0.shape != (7,):
                raise InvalidInput(f"expected 7 null-space increments, got shape {dq0.shape}")
        J = pin.computeFrameJacobian(self.model, self.data, q, self.fid, _LWA)
        T_cur = self._pose if self._pose is not None else self._oMf[self.fid].homogeneous
        out = np.empty(7)
        mu = K.arm_pose_step(J, T_cur, T_target, q, dq0, self._cfg, self._p, out)
        if mu != mu:
            raise InvalidInput(
                "ArmIK.step: non-finite joint values, target pose or null-space increment"
            )
        self.last_manipulability = mu
        return out

    def pose(self, q: np.ndarray) -> np.ndarray:
        """Pose of ``frame`` in the arm base frame (4×4)."""
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return self.data.oMf[self.fid].homogeneous.copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Jacobian 6×7 of ``frame`` (world-aligned, arm base axes)."""
        return pin.computeFrameJacobian(self.model, self.data, self._q(q), self.fid, _LWA).copy()

    def projector(self, q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """The null-space projector ``I − J⁺J`` (7×7) of the ``frame`` task at ``q``."""
        return null_space_projector(self.jacobian(q), tol)

    def immobile_joints(self, q: np.ndarray, tol: float = 1e-6) -> list[str]:
        """Names of the joints that null-space motion cannot move at ``q``."""
        return [self.arm.joint_names[i] for i in immobile_joints(self.projector(q), tol)]

    def solve(
        self, q: np.ndarray, T_target: np.ndarray, tol: float = 1e-10, max_iterations: int = 100
    ) -> IkResult:
        """Iterate :meth:`step` until the position and orientation errors are below ``tol``."""
        q = self._q(q).copy()
        for it in range(max_iterations + 1):
            e = pose_error(self.pose(q), T_target)
            ep, eo = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
            if ep <= tol and eo <= tol:
                return IkResult(q, True, it, ep, eo)
            if it == max_iterations:
                break
            q = self.step(q, T_target)
        return IkResult(q, False, max_iterations, ep, eo)


def immobile_joints(N: np.ndarray, tol: float = 1e-6) -> list[int]:
    """Indices of the joints whose row and column of the projector ``N`` are all below ``tol``:
    no ``q̇0`` can move them without moving the task (Fig. 8b, joint 4)."""
    N = np.asarray(N, dtype=float)
    return [
        i for i in range(N.shape[0]) if np.abs(N[i]).max() < tol and np.abs(N[:, i]).max() < tol
    ]


def _force3(F_ext: np.ndarray) -> np.ndarray:
    F = np.asarray(F_ext, dtype=float)
    if F.size != 3:
        raise InvalidInput(f"Eq. 16 needs a handle force of 3 values [N], got shape {F.shape}")
    return F.reshape(3)


def force_to_joint_velocity(F_ext: np.ndarray, T_fm: np.ndarray, k: float) -> np.ndarray:
    """Eq. 16, general form: ``q̇0 = k · T_fm · F_ext``.

    Args:
        F_ext: Handle force (3) [N], in the frame ``T_fm`` expects.
        T_fm: Force → joint-velocity map: 1×3 (or 3) for one joint, n×3 for all joints.
        k: Gain [rad/(s·N)].
    Returns:
        The desired joint velocity (1 value for a 1×3 map, n for n×3) [rad/s].
    """
    F = _force3(F_ext)
    T = np.atleast_2d(np.asarray(T_fm, dtype=float))
    if T.shape[1] != 3 or not (np.isfinite(F).all() and np.isfinite(T).all()) or not np.isfinite(k):
        raise InvalidInput(f"Eq. 16 needs a finite force (3) and an n×3 map, got {T.shape}")
    return k * (T @ F)


def elbow_force_map(ik: ArmIK, q: np.ndarray, joint: int = 2) -> np.ndarray:
    """A natural ``T_fm`` (1×3, arm base axes): the unit direction in which the elbow moves
    when ``joint`` (0-based; 2 = joint 3) is driven through the null-space projector.

    Pushing the handle that way moves the elbow that way.  Zeros if the joint cannot move.
    """
    q = ik._q(q)
    N = ik.projector(q)
    pin.computeJointJacobians(ik.model, ik.data, q)
    Je = pin.getJointJacobian(ik.model, ik.data, 5, _LWA)[:3]  # joint 5 origin: the elbow
    v = Je @ N[:, joint]
    nv = float(np.linalg.norm(v))
    return (v / nv).reshape(1, 3) if nv > 1e-9 else np.zeros((1, 3))


class CollisionPrevention:
    """The collision-prevention mode: Eq. 16 in the null space, end effector held (Eq. 15).

    Args:
        ik: The arm's IK (its ``frame`` is the end effector held still).
        T_fm: Force → joint-velocity map, 1×3 for ``joint`` only, or 7×3 (general form).
        k: Gain [rad/(s·N)].
        joint: The driven joint's name (1×3 map); the paper drives ``lbr_iiwa_joint_3``.
        corrections: Extra task-only iterations per step (each removes the previous step's
            second-order residual; 1 keeps the drift at the nanometre level).
        deadband: A force this small [N] moves nothing, and a larger one acts less this much
            (``F·(|F| − d)/|F|``: continuous, no step at the threshold).  Eq. 16 has none (0,
            the default): with it, the 0.05 N an F/T sensor's bias drifts by moved joint 3
            0.043 rad in 5 s with the hands off the handle.
    """

    def __init__(
        self,
        ik: ArmIK,
        T_fm: np.ndarray,
        k: float,
        joint: str = "lbr_iiwa_joint_3",
        corrections: int = 1,
        deadband: float = 0.0,
    ) -> None:
        self.ik = ik
        T = np.atleast_2d(np.asarray(T_fm, dtype=float))
        if T.shape not in ((1, 3), (7, 3)):
            raise InvalidInput(f"T_fm: expected 1×3 or 7×3, got {T.shape}")
        if joint not in ik.arm.joint_names:
            raise NameNotFound("arm joint", joint, ik.arm.joint_names)
        self.joint = ik.arm.joint_names.index(joint)
        self.T_fm, self.k, self.corrections = T, float(k), int(corrections)
        if not (np.isfinite(T).all() and np.isfinite(self.k)):
            raise InvalidInput(f"Eq. 16 needs a finite map and gain, got {T.tolist()}, {k}")
        if self.k < 0.0:  # (the map's sign is the geometry's: elbow_force_map)
            raise InvalidInput(
                f"k: expected a gain >= 0 rad/(s·N), got {k:g}: a negative one moves the elbow "
                "into the push instead of away from it"
            )
        if self.corrections < 0:
            raise InvalidInput(f"corrections: expected >= 0, got {corrections}")
        if not deadband >= 0.0 or not np.isfinite(deadband):
            raise InvalidInput(f"deadband: expected a finite number >= 0 N, got {deadband}")
        self.deadband = float(deadband)
        self.T_ref: np.ndarray | None = None

    def start(self, q: np.ndarray) -> None:
        """Freeze the end-effector pose to hold (the mode's pedal was pressed)."""
        self.T_ref = self.ik.pose(q)

    def _within_deadband(self, F: np.ndarray) -> np.ndarray:
        d = self.deadband
        if d == 0.0:
            return F
        n = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
        if n > d:
            return F * ((n - d) / n)
        return F if n != n else np.zeros(3)  # (a NaN goes on to Eq. 16's check)

    def joint_velocity(self, F_ext: np.ndarray) -> np.ndarray:
        """``q̇0`` (7) [rad/s] from the handle force (Eq. 16, less the deadband)."""
        v = force_to_joint_velocity(self._within_deadband(_force3(F_ext)), self.T_fm, self.k)
        if v.shape == (7,):
            return v
        out = np.zeros(7)
        out[self.joint] = v[0]
        return out

    def step(self, q: np.ndarray, F_ext: np.ndarray, dt: float) -> np.ndarray:
        """One control period ``dt`` [s]: the new arm joint positions [rad]."""
        if self.T_ref is None:
            self.start(q)
        # Eq. 16 as joint_velocity(F_ext)·dt in one compiled pass (the map and the gain were
        # checked once, in __init__): this runs every control tick
        F = self._within_deadband(_force3(F_ext))
        dq0 = np.empty(7)
        if not K.eq16_increment(self.T_fm, F, self.k, float(dt), self.joint, dq0):
            raise InvalidInput(f"Eq. 16 needs a finite force (3), got {F.tolist()}")
        q = self.ik.step(q, self.T_ref, dq0)
        for _ in range(self.corrections):
            q = self.ik.step(q, self.T_ref)
        return q
