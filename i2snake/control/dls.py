"""Damped least squares with singularity-robust damping, exact null-space projection, limits.

The one formula behind every IK iteration in i2snake (Eq. 15 of the paper, generalised)::

    dq = w ∘ ( J_w^λ e  +  (I − J_w⁺ J_w) dq0 ),      J_w = J · diag(w)

* ``J^λ = Jᵀ(J Jᵀ + λ²I)⁻¹`` is the singularity-robust inverse of Nakamura & Hanafusa (1986)
  with their adaptive damping ``λ² = λ_max² (1 − μ/μ₀)²`` when the manipulability
  ``μ = √det(J Jᵀ) < μ₀`` and ``λ = 0`` otherwise: away from singularities the step is an
  exact Gauss–Newton step, near them joint speeds stay bounded (≤ |e|/(2λ) at μ = 0).
* ``I − J⁺J`` uses the **exact** (truncated, ``σ < sigma_tol`` dropped) Moore–Penrose inverse,
  not the damped one: a damped projector leaks ``σλ²/(σ²+λ²)`` of the null-space motion into
  the task (research notes §4), the exact one leaks nothing to first order.
* ``w`` are column weights (the joint-limit Jacobian modification of :mod:`.jlm`); ones give
  plain DLS.
* Limits (:func:`limited_increment`): a joint that would cross a position limit is stopped on
  it and the task is re-solved with the remaining joints; then the whole increment is scaled
  so that no joint exceeds its velocity limit × dt (the direction, hence the null-space
  property, is kept).

Task vectors are ``(vx, vy, vz, ωx, ωy, ωz)`` in world-aligned axes (pinocchio's
``LOCAL_WORLD_ALIGNED``).  The paper's Δx(T_a, T_b) — "the 6DOF task-space velocity necessary
to transition from the second to the first homogeneous transformation" — is, by default
(``DlsParams.error = "twist"``), the velocity of the frame moving from ``T_b`` to ``T_a`` in unit
time with a constant twist, ``[R v_b; R ω_b]`` with ``(v_b, ω_b) = log6(T_b⁻¹ T_a)``;
``error = "pose"`` selects the decoupled ``[p_a − p_b; log3(R_a R_bᵀ)]`` of :func:`pose_error`.
Both have the same first-order term; the twist one follows screw-like paths (a tip circling
an axis) with half the one-step error on the screw benchmark.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from i2snake.config.schema import check_bounds, param
from i2snake.control import _kernels as K
from i2snake.errors import InvalidInput


@dataclass(frozen=True, kw_only=True)
class DlsParams:
    """Parameters of one damped-least-squares iteration."""

    mu0: float = param(1e-3, gt=0.0, doc="manipulability √det(J Jᵀ) below which damping starts")
    lambda_max: float = param(0.05, ge=0.0, doc="damping λ at μ = 0")
    sigma_tol: float = param(1e-9, gt=0.0, doc="σ below this counts as 0 in the exact J⁺")
    error: Literal["pose", "twist"] = "twist"  # which Δx (module docstring)
    gain: float = param(
        1.0, gt=0.0, le=1.0, doc="fraction of the pose error corrected per iteration"
    )

    def __post_init__(self) -> None:
        check_bounds(self)

    def vector(self) -> np.ndarray:
        """The kernels' parameter vector."""
        v = np.empty(K.N_PARAMS)
        v[K.P_MU0] = self.mu0
        v[K.P_LAMBDA_MAX] = self.lambda_max
        v[K.P_SIGMA_TOL] = self.sigma_tol
        v[K.P_GAIN] = self.gain
        v[K.P_ERROR] = 1.0 if self.error == "twist" else 0.0
        return v


def _mat(x: np.ndarray, what: str, ndim: int) -> np.ndarray:
    a = np.ascontiguousarray(x, dtype=float)
    if a.ndim != ndim or not np.all(np.isfinite(a)):
        raise InvalidInput(f"{what}: expected a finite {ndim}-D array, got shape {a.shape}")
    return a


def pose_error(T_cur: np.ndarray, T_des: np.ndarray) -> np.ndarray:
    """Δx(T_des, T_cur) = ``[p_des − p_cur; log3(R_des R_curᵀ)]`` [m, rad] (world-aligned).

    The 6-D velocity that takes ``T_cur`` to ``T_des`` in unit time, position and orientation
    decoupled (the paper's Δ_x of Eqs. 3 and 7).
    """
    out = np.empty(6)
    K.pose_error(_mat(T_cur, "T_cur", 2), _mat(T_des, "T_des", 2), out)
    return out


def damped_step(
    J: np.ndarray,
    e: np.ndarray,
    dq0: np.ndarray | None = None,
    params: DlsParams | None = None,
    weights: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """``dq = w ∘ (J_w^λ e + (I − J_w⁺J_w) dq0)`` without limits; returns ``(dq, μ)``."""
    J = _mat(J, "J", 2)
    m, n = J.shape
    e = _mat(e, "e", 1)
    if e.shape != (m,):
        raise InvalidInput(f"e: expected {m} values, got {e.shape}")
    dq0 = np.zeros(n) if dq0 is None else _mat(dq0, "dq0", 1)
    w = np.ones(n) if weights is None else _mat(weights, "weights", 1)
    if dq0.shape != (n,) or w.shape != (n,):
        raise InvalidInput(f"dq0 and weights: expected {n} values")
    dq = np.empty(n)
    s = K.damped_solve(J, e, dq0, w, np.ones(n), (params or DlsParams()).vector(), dq)
    return dq, float(s)


def limited_increment(
    J: np.ndarray,
    e: np.ndarray,
    q: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    dq_max: np.ndarray,
    dq0: np.ndarray | None = None,
    params: DlsParams | None = None,
    weights: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """One limited iteration (see the module docstring); returns ``(q_new, μ)``.

    Args:
        J: Task Jacobian m×n.
        e: Task increment for this iteration, m [m, rad].
        q: Joint positions n.
        lower, upper: Position limits n.
        dq_max: Largest joint increment per iteration n (velocity limit × dt; ``inf`` = none).
        dq0: Desired null-space increment n (``q̇0 · dt``).
        params: Damping parameters.
        weights: Column weights (joint-limit modification), ones if omitted.
    """
    J = _mat(J, "J", 2)
    m, n = J.shape
    arrays = [
        _mat(a, name, 1) for a, name in ((e, "e"), (q, "q"), (lower, "lower"), (upper, "upper"))
    ]
    e, q, lower, upper = arrays
    dq_max = np.ascontiguousarray(dq_max, dtype=float)
    dq0 = np.zeros(n) if dq0 is None else _mat(dq0, "dq0", 1)
    w = np.ones(n) if weights is None else _mat(weights, "weights", 1)
    if e.shape != (m,) or any(a.shape != (n,) for a in (q, lower, upper, dq_max, dq0, w)):
        raise InvalidInput(f"limited_increment: expected e of {m} and joint vectors of {n} values")
    q_out = np.empty(n)
    s = K.limited_step(
        J, e, q, dq0, w, lower, upper, dq_max, (params or DlsParams()).vector(), q_out
    )
    return q_out, float(s)


def null_space_projector(J: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """``I − J⁺J`` (n×n) with the exact pseudo-inverse (singular values below ``tol`` dropped).

    Row/column i of this matrix near zero means joint i cannot move without moving the task
    (see :func:`i2snake.control.nullspace.immobile_joints`).
    """
    J = _mat(J, "J", 2)
    N = np.empty((J.shape[1], J.shape[1]))
    K.projector(J, float(tol), N)
    return N
