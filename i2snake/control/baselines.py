"""The two whole-chain RCM baselines of Fig. 6, on the iiwa + snake (14 DOF).

Both treat the RCM as a task of the single 14-DOF chain
(:class:`~i2snake.model.iiwa.PlatformModel`).
The "shaft" is the line through the snake base along its z axis (the snake base passes the
mouth along the insertion direction); its RCM task is the 2-D offset, in the incision plane
(through the RCM, normal = the insertion direction), of the point where that line crosses the
plane (:func:`~i2snake.control.rcm.rcm_plane_task`).

* **RCM 2D Orth Cart** (Locke & Patel 2007): the 6-D tip task extended by the 2 RCM DOF
  orthogonal to the incision normal, one 8×14 damped least-squares solve::

      dq = [J_tip; J_rcm]^λ · [Δx_tip; −e_rcm]

* **RCM 2D Orth Cart, approach held** (``rcm_2d_orth_cart_fixed_approach``, not in the
  paper): Locke & Patel's solve with 3 more rows that hold the snake base's orientation where
  it started, ``log3(R_hold R_sbᵀ)`` on its angular Jacobian — the constraint the paper puts
  on its dual step ("only the prismatic joint was used, since the approach angle into the
  oesophagus should not change"), whose virtual base then leaves the snake base only its
  insertion.  With it the whole chain has the dual step's 8 DOF for the tip, so the two
  compare on equal terms: one combined 11-row step against the two steps.

* **RCM 2D Orth Pri Cart Sec** (Azimian et al. 2010): the 2-D RCM task primary, the 6-D tip
  task in its null space (task priority, Nakamura–Hanafusa–Yoshikawa form)::

      dq₁ = J_rcm⁺ (−e_rcm),   P = I − J_rcm⁺ J_rcm
      dq  = dq₁ + (J_tip P)^λ (Δx_tip − J_tip dq₁)

  with DLS only on the secondary term, so that the RCM stays exact.  When both tasks can be
  met (the built-in trajectories) this solves the same 8 equations as Locke & Patel's, so the
  two give the same numbers to rounding.

* **RCM 2D Orth Pri Cart Sec, projected** (``rcm_2d_orth_pri_cart_sec_projected``): the
  simpler task-priority form (Chiaverini 1997; the RCM-priority variant of Aghakhani et al.'s
  public code), the Cartesian step projected into the RCM task's null space without
  compensating the primary task's effect on it::

      dq = J_rcm⁺ (−e_rcm) + P · J_tip^λ Δx_tip

  ``J_tip P J_tip^λ ≠ I``, so each iteration achieves only part of the tip task: it converges
  over several iterations, not one.  That is the "slow convergence due to optimizing for
  Cartesian goals in the null-space of the RCM constraint goals" the paper reports for RCM 2D
  Orth Pri Cart Sec; which of the two forms Azimian et al. used could not be checked here
  (their paper was not available), so both are benchmarked.

Limits: position limits for all four (Locke & Patel's, held or not, through the shared
limited DLS step; Azimian's two-level solution is clamped joint-wise), velocity limits × ``dt``
by uniform scaling.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pinocchio as pin

from i2snake.config.schema import check_bounds, param
from i2snake.control import _kernels as K
from i2snake.control.dls import DlsParams
from i2snake.control.rcm import rcm_distance, rcm_plane_task
from i2snake.errors import InvalidInput, NameNotFound
from i2snake.model.iiwa import PlatformModel

METHODS = (
    "rcm_2d_orth_cart",
    "rcm_2d_orth_cart_fixed_approach",
    "rcm_2d_orth_pri_cart_sec",
    "rcm_2d_orth_pri_cart_sec_projected",
)
Method = Literal[
    "rcm_2d_orth_cart",
    "rcm_2d_orth_cart_fixed_approach",
    "rcm_2d_orth_pri_cart_sec",
    "rcm_2d_orth_pri_cart_sec_projected",
]


@dataclass(frozen=True, kw_only=True)
class BaselineParams:
    """Parameters of the whole-chain baselines."""

    dls: DlsParams = field(default_factory=lambda: DlsParams(mu0=1e-5))
    rcm_gain: float = param(
        1.0, gt=0.0, le=1.0, doc="fraction of the RCM error corrected per iteration"
    )
    dt: float | None = param(None, gt=0.0, unit="s")

    def __post_init__(self) -> None:
        check_bounds(self)


class WholeChainRcmIK:
    """One iteration of a whole-chain RCM IK baseline.

    Args:
        platform_model: The 14-DOF arm + snake model.
        T_world_arm_base: Arm base pose in the world (4×4).
        T_world_rcm: RCM frame in the world (z = incision normal).
        method: ``rcm_2d_orth_cart``, ``rcm_2d_orth_cart_fixed_approach``,
            ``rcm_2d_orth_pri_cart_sec`` or ``rcm_2d_orth_pri_cart_sec_projected``.
        params: Parameters.
    """

    def __init__(
        self,
        platform_model: PlatformModel,
        T_world_arm_base: np.ndarray,
        T_world_rcm: np.ndarray,
        method: Method = "rcm_2d_orth_cart",
        params: BaselineParams | None = None,
    ) -> None:
        if method not in METHODS:
            raise NameNotFound("baseline method", method, METHODS)
        self.pm = platform_model
        self.method = method
        self.params = p = params or BaselineParams()
        self.model = platform_model.model
        self.data = self.model.createData()
        self.T_world_arm_base = np.array(T_world_arm_base, dtype=float)
        self.T_base_world = np.linalg.inv(self.T_world_arm_base)
        T_base_rcm = self.T_base_world @ np.asarray(T_world_rcm, dtype=float)
        self.p_rcm = T_base_rcm[:3, 3].copy()
        self.U = T_base_rcm[:3, :2].copy()
        self.n = T_base_rcm[:3, 2].copy()
        self.fid_tip = platform_model.frame_id("snake_tip")
        self.fid_sb = platform_model.frame_id("snake_base")
        self.C = platform_model.C
        self.lower, self.upper = platform_model.lower, platform_model.upper
        self.dq_max = np.full(14, np.inf) if p.dt is None else platform_model.velocity_limit * p.dt
        self._p = p.dls.vector()
        self._zero = np.zeros(14)
        self._ones = np.ones(14)
        self.R_hold: np.ndarray | None = None  # (fixed_approach: the snake base's, at step 1)

    def _kinematics(self, q: np.ndarray):
        qf = self.C @ q
        pin.computeJointJacobians(self.model, self.data, qf)
        pin.updateFramePlacements(self.model, self.data)
        lwa = pin.LOCAL_WORLD_ALIGNED
        J_tip = pin.getFrameJacobian(self.model, self.data, self.fid_tip, lwa) @ self.C
        J_sb = pin.getFrameJacobian(self.model, self.data, self.fid_sb, lwa) @ self.C
        T_tip = self.data.oMf[self.fid_tip].homogeneous
        T_sb = self.data.oMf[self.fid_sb].homogeneous
        return T_tip, J_tip, T_sb, J_sb

    def step(self, q: np.ndarray, T_world_tip_desired: np.ndarray) -> np.ndarray:
        """One iteration: the new 14 coordinates (arm 7, snake 7)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (14,) or not np.isfinite(q).all():
            raise InvalidInput(f"expected 14 finite coordinates, got shape {q.shape}")
        T_des = self.T_base_world @ np.asarray(T_world_tip_desired, dtype=float)
        if not np.isfinite(T_des).all():
            raise InvalidInput("non-finite desired tip pose")
        T_tip, J_tip, T_sb, J_sb = self._kinematics(q)
        e_tip = np.empty(6)
        K.task_error(T_tip, T_des, self._p, e_tip)  # Δx (gain included), as for the dual step
        e_rcm, J_rcm = rcm_plane_task(T_sb, J_sb, self.p_rcm, self.U, self.n)
        r = -self.params.rcm_gain * e_rcm
        out = np.empty(14)
        if self.method in ("rcm_2d_orth_cart", "rcm_2d_orth_cart_fixed_approach"):
            rows, rhs = [J_tip, J_rcm], [e_tip, r]
            if self.method == "rcm_2d_orth_cart_fixed_approach":
                if self.R_hold is None:
                    self.R_hold = T_sb[:3, :3].copy()
                e_rot = np.empty(3)
                K.log3(np.ascontiguousarray(self.R_hold @ T_sb[:3, :3].T), e_rot)
                rows.append(J_sb[3:])
                rhs.append(self.params.rcm_gain * e_rot)
            J = np.ascontiguousarray(np.vstack(rows))
            K.limited_step(
                J,
                np.concatenate(rhs),
                q,
                self._zero,
                self._ones,
                self.lower,
                self.upper,
                self.dq_max,
                self._p,
                out,
            )
            return out
        # Azimian: RCM primary (exact pseudo-inverse), Cartesian secondary (damped)
        J_rcm = np.ascontiguousarray(J_rcm)
        A = J_rcm @ J_rcm.T
        Jr_pinv = J_rcm.T @ np.linalg.solve(A, np.eye(2))
        dq1 = Jr_pinv @ r
        P = np.eye(14) - Jr_pinv @ J_rcm
        dq2 = np.empty(14)
        if self.method == "rcm_2d_orth_pri_cart_sec_projected":
            # the tip task's own DLS step, projected: the primary task's effect uncompensated
            K.damped_solve(
                np.ascontiguousarray(J_tip), e_tip, self._zero, self._ones, self._ones, self._p, dq2
            )
            dq = dq1 + P @ dq2
        else:
            JP = np.ascontiguousarray(J_tip @ P)
            K.damped_solve(
                JP, e_tip - J_tip @ dq1, self._zero, self._ones, self._ones, self._p, dq2
            )
            dq = dq1 + dq2
        scale = min(1.0, float(np.min(self.dq_max / np.maximum(np.abs(dq), 1e-300))))
        return np.clip(q + scale * dq, self.lower, self.upper)

    # -- evaluation (the real chain) ---------------------------------------------------------
    def tip_pose(self, q: np.ndarray) -> np.ndarray:
        """Snake tip pose in the world (4×4)."""
        return self.T_world_arm_base @ self.pm.frame_pose(q, "snake_tip")

    def rcm_error(self, q: np.ndarray) -> float:
        """Distance [m] from the RCM to the snake base's z line."""
        return rcm_distance(self.pm.frame_pose(q, "snake_base"), self.p_rcm)
