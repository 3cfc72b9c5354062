"""Control algorithms of the i²Snake platform (pure core: numpy, pinocchio, numba).

What the teleoperation runtime calls, one control period at a time:

* dual-step IK (Eqs. 1–9): :class:`DualStepIK` — ``initial_state(q_arm, q_snake)`` once, then
  ``step(state, T_world_tip_desired, dq0_arm=None) -> DualStepState`` per period;
* the iiwa's DLS + null-space + limits step (Eq. 15): :class:`ArmIK` —
  ``step(q, T_base_target, dq0=None) -> q``;
* collision prevention (Eq. 16): :class:`CollisionPrevention` — ``start(q)``, then
  ``step(q, F_ext, dt) -> q``; :func:`force_to_joint_velocity` is Eq. 16 itself and
  :meth:`ArmIK.projector` / :meth:`ArmIK.immobile_joints` show which joints cannot move;
* an instrument's tip position + pointing axis (teleoperation, issue #5):
  :class:`InstrumentIK` — ``step(q, p_exit_des, z_exit_des) -> q``; :func:`grasper_command`;
* admittance (Eqs. 10–12): :class:`Admittance` — ``step(wrench)`` every 50 µs, ``pose``.

Modules: :mod:`.dls` (damped least squares, exact projector, limits, Δx), :mod:`.nullspace`,
:mod:`.rcm` (virtual chain, RCM geometry), :mod:`.dual_step`, :mod:`.baselines`,
:mod:`.jlm`, :mod:`.admittance`, :mod:`.instrument_ik`, :mod:`.benchmarks` (Figs. 6 and 8).
"""

from i2snake.control.admittance import Admittance, AdmittanceParams
from i2snake.control.baselines import BaselineParams, WholeChainRcmIK
from i2snake.control.dls import (
    DlsParams,
    damped_step,
    limited_increment,
    null_space_projector,
    pose_error,
)
from i2snake.control.dual_step import DualStepIK, DualStepParams, DualStepState
from i2snake.control.instrument_ik import InstrumentIK, InstrumentIKParams, grasper_command
from i2snake.control.jlm import JlmParams, jlm_gains
from i2snake.control.nullspace import (
    ArmIK,
    CollisionPrevention,
    IkResult,
    elbow_force_map,
    force_to_joint_velocity,
    immobile_joints,
)
from i2snake.control.rcm import VirtualRcmChain, rcm_distance

__all__ = [
    "Admittance",
    "AdmittanceParams",
    "ArmIK",
    "BaselineParams",
    "CollisionPrevention",
    "DlsParams",
    "DualStepIK",
    "DualStepParams",
    "DualStepState",
    "IkResult",
    "InstrumentIK",
    "InstrumentIKParams",
    "JlmParams",
    "VirtualRcmChain",
    "WholeChainRcmIK",
    "damped_step",
    "elbow_force_map",
    "force_to_joint_velocity",
    "grasper_command",
    "immobile_joints",
    "jlm_gains",
    "limited_increment",
    "null_space_projector",
    "pose_error",
    "rcm_distance",
]
