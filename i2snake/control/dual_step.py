"""The dual-step IK through a virtual RCM-based chain (Eqs. 1–9 of the paper).

One :meth:`DualStepIK.step` is one iteration of both steps:

1. **Virtual chain** (Eqs. 3–6): ``ẋ_vir,e = Δx(T_d,e, T_vir,e)``; ``q̇_vir = J_vir^† ẋ_vir,e``
   over the enabled virtual base joints and the snake's 7 coordinates (the snake's columns
   through the joint-limit Jacobian modification, :mod:`.jlm`); ``q_vir += Δt q̇_vir``; then
   ``T_vir,p = f_vir,p(q_vir)`` — the snake base pose the virtual base now asks for.
2. **Pre-RCM chain** (Eq. 7): the iiwa is *solved* to reach ``T_vir,p`` — up to
   ``arm_iterations`` (default 4) :class:`~i2snake.control.nullspace.ArmIK` iterations (DLS +
   exact null-space projector + limits) on its ``snake_base`` frame, stopping early once an
   iteration moves no joint by more than ``arm_tolerance``.  The paper runs the KUKA IK at
   > 50 kHz and the virtual chain at > 1 kHz, i.e. several arm iterations per virtual one;
   Gauss–Newton converges quadratically, so 2–3 iterations reach rounding error.  The first
   iteration may carry a null-space increment (collision prevention during teleoperation).
3. ``q = [q_pre; q_pos]`` (Eqs. 8–9): the arm's 7 joints and the snake's 7 coordinates.

``insertion_length`` (default 1 m) sets the metric of step (i)'s least-norm solve: the
insertion joint's column is weighted by it (``dq = W (J W)^† ẋ``, ``W`` diagonal, ``L`` on the
insertion's column and 1 on the others), so that ``L`` metres of insertion cost as much as
1 rad of a snake coordinate.  The paper's ``J†`` is unweighted, which makes 1 m ≡ 1 rad;
metres and radians have no common unit, so this is a choice, and it decides how the
redundancy of the 8 DOF is shared between the insertion (the arm) and the bending (the
snake).  The damping's threshold ``virtual.mu0`` applies to ``J W``, whose manipulability
falls about as ``L``.

Because ``T_vir,p`` lies on a chain rooted at the RCM whose last base joint slides along its
own z axis, the snake base's z line passes through the RCM by construction; the only RCM error
left is the arm's one-iteration residual in reaching ``T_vir,p``.  ``Δt·gain = 1`` (a full
Gauss–Newton correction per iteration) by default.

Frames: the caller gives world poses; inside, everything is in the arm base frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from i2snake.config.platform import Platform
from i2snake.config.schema import check_bounds, param
from i2snake.control import _kernels as K
from i2snake.control.dls import DlsParams, pose_error
from i2snake.control.jlm import JlmParams
from i2snake.control.nullspace import ArmIK
from i2snake.control.rcm import BASE_JOINTS, VirtualRcmChain, rcm_distance
from i2snake.errors import InvalidInput
from i2snake.model.iiwa import ArmModel
from i2snake.model.snake import SnakeModel
from i2snake.model.views import frame_pose_view


@dataclass(frozen=True, kw_only=True)
class DualStepParams:
    """Parameters of the dual-step IK."""

    virtual_joints: tuple[str, ...] = ("insertion",)  # the paper: the prismatic joint only
    virtual: DlsParams = field(default_factory=lambda: DlsParams(mu0=1e-4))
    arm: DlsParams = field(default_factory=DlsParams)
    jlm: JlmParams = field(default_factory=JlmParams)
    arm_iterations: int = param(4, ge=1, doc="iiwa iterations per call (step ii solves to T_vir,p)")
    arm_tolerance: float = param(
        1e-13, ge=0.0, unit="rad", doc="stop step ii when |Δq_arm| is below"
    )
    dt: float | None = param(
        None, gt=0.0, unit="s", doc="control period for velocity limits (None: none)"
    )
    insertion_length: float = param(
        1.0,
        ge=1e-3,
        le=10.0,
        unit="m",
        doc="metric of step (i)'s least-norm solve: an insertion of L metres costs as much as "
        "1 rad of a snake coordinate (a column weight L on the insertion joint); 1 m: the "
        "paper's plain J†. Smaller: the snake bends more and the arm inserts less. "
        "virtual.mu0 is judged on the weighted Jacobian, whose manipulability falls about "
        "as L: scale mu0 with L to keep the damping where it was",
    )

    def __post_init__(self) -> None:
        check_bounds(self)

    def _problems(self) -> list[tuple[str, str]]:
        return virtual_joint_problems(self.virtual_joints, self.insertion_length)


def virtual_joint_problems(
    joints: tuple[str, ...], insertion_length: float = 1.0
) -> list[tuple[str, str]]:
    """``[(key, expected)]`` if ``joints`` names a joint the virtual base lacks, or if an
    ``insertion_length`` is set for a virtual base without the insertion (it would do
    nothing)."""
    bad = [j for j in joints if j not in BASE_JOINTS]
    if bad:
        return [("virtual_joints", f"unknown joint {bad[0]!r}; valid: {', '.join(BASE_JOINTS)}")]
    if insertion_length != 1.0 and "insertion" not in joints:
        return [
            (
                "insertion_length",
                "weights the insertion joint, which virtual_joints leaves out: add "
                "'insertion' or leave insertion_length at 1",
            )
        ]
    return []


@dataclass(frozen=True)
class DualStepState:
    """The dual-step IK's state: arm joints (7), virtual base joints (4), snake (7)."""

    q_arm: np.ndarray
    q_base: np.ndarray
    q_snake: np.ndarray

    @property
    def q(self) -> np.ndarray:
        """Eq. 8: the real chain's 14 coordinates ``[q_pre; q_pos]``."""
        return np.concatenate([self.q_arm, self.q_snake])


class DualStepIK:
    """Dual-step IK of the iiwa + snake with the RCM at the mouth.

    Args:
        platform: Platform configuration (arm, mount, snake).
        T_world_arm_base: Arm base pose in the world (4×4).
        T_world_rcm: RCM frame in the world (4×4; z = insertion direction).
        params: Parameters.
        arm, snake: Prebuilt models (built from ``platform`` if omitted).
    """

    def __init__(
        self,
        platform: Platform,
        T_world_arm_base: np.ndarray,
        T_world_rcm: np.ndarray,
        params: DualStepParams | None = None,
        arm: ArmModel | None = None,
        snake: SnakeModel | None = None,
    ) -> None:
        self.params = p = params or DualStepParams()
        self.arm = arm or ArmModel(platform)
        self.snake = snake or SnakeModel(platform.snake)
        self.T_world_arm_base = np.array(T_world_arm_base, dtype=float)
        self.T_base_world = np.linalg.inv(self.T_world_arm_base)
        self.arm_ik = ArmIK(self.arm, "snake_base", p.arm, p.dt)
        self.cols = VirtualRcmChain.columns(tuple(p.virtual_joints))
        self.set_rcm(T_world_rcm)
        n = len(self.cols)
        self._cfg = np.empty((4, n))
        self._cfg[K.CFG_LOWER] = self.vchain.lower[self.cols]
        self._cfg[K.CFG_UPPER] = self.vchain.upper[self.cols]
        vmax = np.concatenate([np.full(4, np.inf), self.snake.velocity_limit])[self.cols]
        self._cfg[K.CFG_DQ_MAX] = np.inf if p.dt is None else vmax * p.dt
        # the weighted least norm: min Σ (dq_j / w_j)², metres of insertion over L
        self._cfg[K.CFG_WEIGHT] = np.where(
            self.cols == BASE_JOINTS.index("insertion"), p.insertion_length, 1.0
        )
        self._mask = (self.cols >= 4).astype(float)  # JLM on the snake's coordinates only
        self._jlm = p.jlm.vector()
        self._pv = p.virtual.vector()
        self._T_vir_p = np.empty((4, 4))
        self.last_T_vir_p = np.eye(4)

    def set_rcm(self, T_world_rcm: np.ndarray) -> None:
        """Put the RCM frame (world, 4×4; z = insertion direction) elsewhere: the virtual
        chain is rebuilt on it (a state made for the old one must be re-made with
        :meth:`initial_state`)."""
        T = np.array(T_world_rcm, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InvalidInput(f"expected a finite 4×4 RCM frame, got shape {T.shape}")
        self.T_world_rcm = T
        self.T_base_rcm = self.T_base_world @ self.T_world_rcm
        self.vchain = VirtualRcmChain(self.snake, self.T_base_rcm)
        # [R | p] of the virtual chain's tip, live in its data (None: the 4×4 every call)
        self._tip_pose = frame_pose_view(self.vchain.data, self.vchain.fid_tip)
        self._Csel = np.ascontiguousarray(self.vchain.C[:, self.cols])

    def __getstate__(self) -> dict:
        # the view aliases the virtual chain's pinocchio data: a copy gets a view of its own
        return {k: v for k, v in self.__dict__.items() if k != "_tip_pose"}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._tip_pose = frame_pose_view(self.vchain.data, self.vchain.fid_tip)

    # -- state -------------------------------------------------------------------------------
    def initial_state(self, q_arm: np.ndarray, q_snake: np.ndarray) -> DualStepState:
        """The state for the arm and snake at ``q_arm``, ``q_snake``, with the virtual base
        from Eq. 1 (``T_vir,p = T_pre,e``)."""
        q_arm = self.arm.check_q(q_arm).copy()
        q_snake = self.snake.check_q(q_snake).copy()
        q_base = self.vchain.initial_base(self.arm.frame_pose(q_arm, "snake_base"))
        return DualStepState(q_arm, q_base, q_snake)

    # -- one iteration -----------------------------------------------------------------------
    def step(
        self,
        state: DualStepState,
        T_world_tip_desired: np.ndarray,
        dq0_arm: np.ndarray | None = None,
    ) -> DualStepState:
        """One iteration of both steps (Eqs. 3–9) towards the desired tip pose (world, 4×4).

        ``dq0_arm`` is an optional null-space increment for the arm (7) [rad].  The joints'
        velocity limits hold per step only with ``params.dt`` (the control period); without
        it a step goes the whole way the damped least squares gives (a 2 cm target: 2 cm).
        """
        qv = self._virtual_step(state, T_world_tip_desired)
        q_arm = self.arm_ik.step(state.q_arm, self._T_vir_p, dq0_arm)  # Eq. 7
        for _ in range(self.params.arm_iterations - 1):  # step (ii): solve the iiwa to T_vir,p
            q_new = self.arm_ik.step(q_arm, self._T_vir_p)
            small = K.max_abs_diff(q_new, q_arm) <= self.params.arm_tolerance
            q_arm = q_new
            if small:
                break
        return DualStepState(q_arm, qv[:4], qv[4:])

    def snake_step(self, state: DualStepState, T_world_tip_desired: np.ndarray) -> np.ndarray:
        """The snake's coordinates (7) after one :meth:`step` towards the desired tip pose:
        step (i) alone (the arm's step (ii) does not change them)."""
        return self._virtual_step(state, T_world_tip_desired)[4:]

    def _virtual_step(self, state: DualStepState, T_world_tip_desired: np.ndarray) -> np.ndarray:
        """Step (i) (Eqs. 3–6): the virtual chain's new ``qv = [q_base; q_snake]`` (11), with
        ``T_vir,p`` left in ``self._T_vir_p`` (and a copy in ``last_T_vir_p``)."""
        T_world_des = np.asarray(T_world_tip_desired, dtype=float)
        if T_world_des.shape != (4, 4):
            raise InvalidInput(f"expected a 4×4 desired tip pose, got shape {T_world_des.shape}")
        q_base = np.asarray(state.q_base, dtype=float)
        q_snake = np.asarray(state.q_snake, dtype=float)
        if q_base.shape != (4,) or q_snake.shape != (7,) or np.shape(state.q_arm) != (7,):
            raise InvalidInput(
                "DualStepIK.step: expected a state of 7 arm, 4 virtual, 7 snake values"
            )
        vc = self.vchain
        # compiled: T_des in the arm base, qv = [q_base; q_snake], the chain's C·qv — then
        # (after pinocchio's Jacobian) J·C_sel, the JLM step of the enabled coordinates and
        # Eq. 6; the same steps as the numpy expressions, without their per-call overhead
        T_des, qv, q_full = np.empty((4, 4)), np.empty(11), np.empty(vc.C.shape[0])
        K.dual_step_prepare(
            self.T_base_world,
            T_world_des,
            q_base,
            q_snake,
            vc.C,
            T_des,
            qv,
            q_full,
        )
        J = pin.computeFrameJacobian(vc.model, vc.data, q_full, vc.fid_tip, pin.LOCAL_WORLD_ALIGNED)
        T_cur = self._tip_pose
        if T_cur is None:
            T_cur = vc.data.oMf[vc.fid_tip].homogeneous
        mu = K.dual_step_snake(
            J,
            self._Csel,
            self.cols,
            T_cur,
            T_des,
            qv,
            self._cfg,
            self._mask,
            self._jlm,
            self._pv,
            vc.T_root_virb,
            self._T_vir_p,
        )
        if mu != mu:
            raise InvalidInput("DualStepIK.step: non-finite state or desired pose")
        self.last_T_vir_p = self._T_vir_p.copy()
        return qv

    def solve(
        self,
        state: DualStepState,
        T_world_tip_desired: np.ndarray,
        tol: float = 1e-9,
        max_iterations: int = 200,
    ) -> tuple[DualStepState, bool, int]:
        """Iterate :meth:`step` until the real tip is within ``tol`` [m, rad] of the target and
        the RCM error is below ``tol`` [m]; returns ``(state, converged, iterations)``."""
        for it in range(max_iterations + 1):
            e = pose_error(self.tip_pose(state), T_world_tip_desired)
            if max(np.linalg.norm(e[:3]), np.linalg.norm(e[3:]), self.rcm_error(state)) <= tol:
                return state, True, it
            if it < max_iterations:
                state = self.step(state, T_world_tip_desired)
        return state, False, max_iterations

    # -- the real chain ----------------------------------------------------------------------
    def snake_base_pose(self, state: DualStepState) -> np.ndarray:
        """Snake base pose in the world from the arm's joints (the real chain)."""
        return self.T_world_arm_base @ self.arm.frame_pose(state.q_arm, "snake_base")

    def tip_pose(self, state: DualStepState) -> np.ndarray:
        """Snake tip pose in the world from the real chain (arm FK ∘ snake FK)."""
        return self.snake_base_pose(state) @ self.snake.frame_pose(state.q_snake, "tip")

    def rcm_error(self, state: DualStepState) -> float:
        """Distance [m] from the RCM to the snake base's z line of the real chain."""
        return rcm_distance(self.snake_base_pose(state), self.T_world_rcm[:3, 3])
