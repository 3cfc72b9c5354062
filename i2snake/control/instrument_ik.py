"""IK of one 5-DOF instrument: tip position and pointing axis (5-D task), and the grasper.

Issue #5, teleoperation: the master can drive either instrument; its IK controls the tool tip's
position (3) and the direction of its z axis (2), in the instrument's channel-exit frame (the
caller converts the master command from the camera frame).  The roll about the pointing axis is
free: with 5 hinges and a 5-D task there is no redundancy left to control it, so it is whatever
the solution gives.

Task error (``e``, 5 values, :meth:`InstrumentIK.task_error`)::

    e = [ p_des − p_tip                        (3, channel-exit frame)  [m]
          θ · u                                 (2, tip frame x/y)       [rad] ]

with ``d = R_exit_tipᵀ z_des`` the desired pointing axis seen from the tip, ``θ = ∠(z_tip, z_des)
= atan2(|d_xy|, d_z)`` and ``u = (−d_y, d_x)/|d_xy|`` — i.e. the rotation vector of the
*smallest* rotation taking the current axis onto the desired one, expressed in the tip frame,
whose z component is zero by construction (a roll never changes ``e``'s norm).  Unlike
``z_tip × z_des`` (norm ``sin θ``) it grows monotonically up to π, so a Gauss–Newton step never
heads for the antipodal axis.  At the antipode itself (``d = −z``) the axis is undefined; ``u``
is then taken as the tip's x axis.

Task Jacobian (5×5, :meth:`InstrumentIK.task_jacobian`), defined as ``J = −∂e/∂q`` so that
``e(q + dq) ≈ e(q) − J dq``: the position rows are the translational rows of the geometric
Jacobian in the exit frame; for the pointing rows, with ``ω`` the tip's angular velocity in the
tip frame (``J_local[3:]``), ``ḋ = d × ω = [d]ₓ ω`` and, writing ``f(d) = g(ρ, d_z) (−d_y, d_x)``
with ``ρ = |d_xy|`` and ``g = θ/ρ``::

    ∂f/∂d = g [[0, −1, 0], [1, 0, 0]] + (−d_y, d_x)ᵀ (h d_x, h d_y, −1),
    h = (∂g/∂ρ)/ρ = (ρ d_z − θ)/ρ³      (series near θ = 0: g ≈ 1 + θ²/6, h ≈ −2/3 − θ²/5)

    J_pointing = −∂f/∂d · [d]ₓ · J_local[3:]

At ``θ = 0`` this is ``J_local[3:5]``: the error is reduced by turning about the tip's x and y.

One :meth:`InstrumentIK.step` is one damped-least-squares iteration
(:func:`i2snake.control.dls.limited_increment`: Nakamura–Hanafusa damping, joints stopped on
their position limits, the increment scaled to ``velocity_limit · dt``), with three choices
of this module:

* positions are divided by ``length_scale`` (default: the straight length from the first hinge
  to the tip, 26 mm) so that ``mu0`` and ``lambda_max`` apply to a dimensionless task (the
  scaled ``|det J|`` has a median of 8e-3 over the joint space; 6 % of it is below
  ``mu0 = 1e-3``);
* ``λ_max`` is capped at ``error_damping · |e_scaled|``: damping is needed against large
  steps, so it fades as the error does and a reachable target is converged onto with exact
  Gauss–Newton steps even where it is near a singularity (plain damping converges only
  linearly there); the step stays bounded (≤ ``1/(2·error_damping)`` rad at μ = 0);
* the task increment is shortened *before* the limits are applied, so that the free DLS step
  fits ``dq_max``: a joint is stopped on a limit only if the step actually taken reaches it
  (clipping the full Gauss–Newton step on a far limit and then scaling it down is not a
  descent direction, and stalls at joint-limit corners).

The straight instrument (``q = 0``) is singular: the tip cannot move along its axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from i2snake.config.schema import check_bounds, param
from i2snake.control import _kernels as K
from i2snake.control.dls import DlsParams
from i2snake.control.nullspace import IkResult
from i2snake.errors import InvalidInput
from i2snake.model.instrument import InstrumentModel

_SMALL_ANGLE = 1e-4  # [rad] below this, g and h use their series
_ANTIPODE = 1e-9  # |d_xy| below this with d_z < 0: the pointing axis is reversed


@dataclass(frozen=True, kw_only=True)
class InstrumentIKParams:
    """Parameters of the instrument's DLS iteration (task scaled: positions / ``length_scale``)."""

    mu0: float = param(1e-3, gt=0.0, doc="scaled manipulability |det J| below which damping starts")
    lambda_max: float = param(0.05, ge=0.0, doc="damping λ at μ = 0 (scaled task units)")
    error_damping: float = param(
        1.0, gt=0.0, doc="λ is at most this × |scaled e|: no damping left once on target"
    )
    sigma_tol: float = param(1e-9, gt=0.0, doc="σ below this counts as 0 in the exact J⁺")
    gain: float = param(1.0, gt=0.0, le=1.0, doc="fraction of the task error corrected per step")
    length_scale: float | None = param(
        None, unit="m", gt=0.0, doc="position scale of the task; None: first hinge to tip"
    )

    def __post_init__(self) -> None:
        check_bounds(self)


def pointing_error(R_exit_tip: np.ndarray, z_exit_des: np.ndarray) -> np.ndarray:
    """``θ·u`` (2,) [rad]: the smallest rotation taking the tip's z onto ``z_exit_des``, in the
    tip frame's x/y (module docstring).  ``z_exit_des`` must be a unit vector."""
    return _pointing(np.asarray(R_exit_tip, dtype=float).T @ z_exit_des)[0]


def _pointing(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``f(d)`` (2,) and ``∂f/∂d · [d]ₓ`` (2×3) for the desired axis ``d`` in the tip frame."""
    dx, dy, dz = d
    rho = math.hypot(dx, dy)
    theta = math.atan2(rho, dz)
    if rho < _ANTIPODE and dz < 0.0:
        # reversed axis: turn about the tip's x; the Jacobian of the aligned case (−[I₂ 0])
        return np.array([math.pi, 0.0]), np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    if theta < _SMALL_ANGLE:
        g = 1.0 + theta * theta / 6.0
        h = -2.0 / 3.0 - theta * theta / 5.0
    else:
        g = theta / rho
        h = (rho * dz - theta) / rho**3
    a = np.array([-dy, dx])
    Df = np.outer(a, (h * dx, h * dy, -1.0))
    Df[0, 1] -= g
    Df[1, 0] += g
    d_cross = np.array([[0.0, -dz, dy], [dz, 0.0, -dx], [-dy, dx, 0.0]])
    return g * a, Df @ d_cross


def grasper_command(grip_master: float, limits: tuple[float, float], gain: float = 1.0) -> float:
    """The grasper opening [rad] for the master's grip angle [rad]: ``clip(gain · grip, limits)``.

    Args:
        grip_master: The master's grip angle [rad] (the angle between the two EM sensors, or the
            keyboard's grip value).
        limits: ``(lower, upper)`` grasper opening [rad] (``platform.instrument.grasper_limits``).
        gain: Grasper radians per master radian (1.0: the jaws open as much as the fingers).

    Non-finite input raises :class:`InvalidInput` (the caller holds the last command).
    """
    lo, hi = (float(v) for v in limits)
    g, grip = float(gain), float(grip_master)
    if not all(math.isfinite(v) for v in (lo, hi, g, grip)) or lo > hi:
        raise InvalidInput(
            f"grasper_command: expected finite grip, gain and limits lower <= upper, "
            f"got grip={grip_master!r} gain={gain!r} limits={limits!r}"
        )
    return min(max(g * grip, lo), hi)


class InstrumentIK:
    """One DLS iteration per call on the tip position and pointing axis of an instrument.

    Args:
        model: The instrument model (hinges ``q`` (5) [rad], tip in the channel-exit frame).
        params: Damping parameters and the task's position scale.
        dt: Control period [s]: each step moves a hinge at most ``velocity_limit · dt``;
            ``None``: no velocity limit (pure IK).

    Targets are ``p_exit_des`` (3) [m] and ``z_exit_des`` (3, normalised here) in the
    channel-exit frame; ``deployed`` [m] is the shaft length out of the channel (``None``: the
    configured one).
    """

    def __init__(
        self,
        model: InstrumentModel,
        params: InstrumentIKParams | None = None,
        dt: float | None = None,
    ) -> None:
        self.model = model
        self.params = params or InstrumentIKParams()
        if dt is not None and not (math.isfinite(dt) and dt > 0.0):
            raise InvalidInput(f"dt: expected a positive period [s] or None, got {dt!r}")
        self.dt = dt
        cfg = model.cfg
        self.length_scale = self.params.length_scale or (
            cfg.hinges * cfg.hinge_spacing + cfg.jaw_length
        )
        self._scale = np.array([1.0 / self.length_scale] * 3 + [1.0, 1.0])
        # the DLS kernels' parameter vector, λ_max set per step (a DlsParams per step, checked,
        # cost more than the step's solves); the null-space term and the weights: none
        p = self.params
        self._dls = DlsParams(mu0=p.mu0, lambda_max=p.lambda_max, sigma_tol=p.sigma_tol).vector()
        n = model.dof
        self._zeros, self._ones = np.zeros(n), np.ones(n)

    @property
    def lower(self) -> np.ndarray:
        """Hinge lower limits [rad] (5)."""
        return self.model.lower

    @property
    def upper(self) -> np.ndarray:
        """Hinge upper limits [rad] (5)."""
        return self.model.upper

    def _vec(self, x: np.ndarray, n: int, what: str) -> np.ndarray:
        a = np.asarray(x, dtype=float)
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise InvalidInput(f"{what}: expected {n} finite values, got {x!r}")
        return a

    def _axis(self, z: np.ndarray) -> np.ndarray:
        z = self._vec(z, 3, "z_exit_des")
        n = float(np.linalg.norm(z))
        if n < 1e-12:
            raise InvalidInput(f"z_exit_des: expected a non-zero axis, got {z!r}")
        return z / n

    def _deployed(self, deployed: float | None) -> float | None:
        if deployed is not None and not math.isfinite(float(deployed)):
            raise InvalidInput(f"deployed: expected a finite length [m], got {deployed!r}")
        return deployed

    def _error_and_jacobian(
        self, q: np.ndarray, p_des: np.ndarray, z_des: np.ndarray, deployed: float | None
    ) -> tuple[np.ndarray, np.ndarray]:
        T, J_base, J_local = self.model.tip_pose_and_jacobians(q, deployed)
        f, Dfx = _pointing(T[:3, :3].T @ z_des)
        e = np.concatenate([p_des - T[:3, 3], f])
        J = np.empty((5, self.model.dof))
        J[:3] = J_base[:3]
        J[3:] = -Dfx @ J_local[3:]
        return e, J

    def task_error(
        self,
        q: np.ndarray,
        p_exit_des: np.ndarray,
        z_exit_des: np.ndarray,
        deployed: float | None = None,
    ) -> np.ndarray:
        """``e`` (5,): position error [m] (exit frame) and pointing error [rad] (tip x/y)."""
        q = self._vec(q, self.model.dof, "q")
        T = self.model.tip_pose(q, self._deployed(deployed))
        p = self._vec(p_exit_des, 3, "p_exit_des")
        return np.concatenate([p - T[:3, 3], pointing_error(T[:3, :3], self._axis(z_exit_des))])

    def task_jacobian(
        self, q: np.ndarray, z_exit_des: np.ndarray, deployed: float | None = None
    ) -> np.ndarray:
        """``J = −∂e/∂q`` (5×5): rows vx vy vz [m/rad] (exit frame), pointing [rad/rad]."""
        q = self._vec(q, self.model.dof, "q")
        z = self._axis(z_exit_des)
        return self._error_and_jacobian(q, np.zeros(3), z, self._deployed(deployed))[1]

    def step(
        self,
        q: np.ndarray,
        p_exit_des: np.ndarray,
        z_exit_des: np.ndarray,
        deployed: float | None = None,
        dq_max: np.ndarray | None = None,
    ) -> np.ndarray:
        """One limited DLS iteration: the new hinge angles [rad] (5).

        Args:
            q: Current hinge angles [rad].
            p_exit_des: Desired tip position in the channel-exit frame [m].
            z_exit_des: Desired pointing axis in the channel-exit frame (any non-zero length).
            deployed: Deployed shaft length [m] (``None``: the configured one).
            dq_max: Largest hinge increment of this step [rad] (5); default
                ``velocity_limit · dt`` (none if ``dt`` is ``None``).

        The result is always within the hinge limits (a start outside them is not pushed
        further out) and finite; unreachable or singular targets give a damped, bounded step
        towards the nearest reachable task.  Non-finite input raises :class:`InvalidInput`.
        """
        q = self._vec(q, self.model.dof, "q")
        p = self._vec(p_exit_des, 3, "p_exit_des")
        e, J = self._error_and_jacobian(q, p, self._axis(z_exit_des), self._deployed(deployed))
        if dq_max is None:
            dq_max = (
                np.full(self.model.dof, np.inf)
                if self.dt is None
                else self.model.velocity_limit * self.dt
            )
        dq_max = np.ascontiguousarray(dq_max, dtype=float)
        if dq_max.shape != (self.model.dof,) or np.any(np.isnan(dq_max)) or np.any(dq_max < 0):
            raise InvalidInput(f"dq_max: expected {self.model.dof} values >= 0, got {dq_max!r}")
        s = self._scale
        e_s = s * e
        lam = min(self.params.lambda_max, self.params.error_damping * float(np.linalg.norm(e_s)))
        q = np.ascontiguousarray(q)
        dls = self._dls.copy()
        dls[K.P_LAMBDA_MAX] = lam
        J_s = s[:, None] * J
        e_s = e_s * self.params.gain
        # shorten the task increment first so that the free DLS step fits dq_max: the limits
        # are then applied to the step actually taken (scaling a large step that was clipped
        # on a far limit afterwards is not a descent direction).  The kernels of damped_step
        # and limited_increment, called directly: every input is checked or made here
        ones, zeros = self._ones, self._zeros
        dq_free = np.empty(self.model.dof)
        K.damped_solve(J_s, e_s, zeros, ones, ones, dls, dq_free)
        ratio = float(np.max(np.abs(dq_free) / np.maximum(dq_max, 1e-300)))
        if ratio > 1.0:
            e_s = e_s / ratio
        q_new = np.empty(self.model.dof)
        K.limited_step(J_s, e_s, q, zeros, ones, self.lower, self.upper, dq_max, dls, q_new)
        return q_new

    def solve(
        self,
        q: np.ndarray,
        p_exit_des: np.ndarray,
        z_exit_des: np.ndarray,
        deployed: float | None = None,
        *,
        tol_m: float = 1e-10,
        tol_rad: float = 1e-10,
        max_iterations: int = 100,
        max_step: float = 0.3,
    ) -> IkResult:
        """Iterate :meth:`step` until ``|e_position| ≤ tol_m`` and ``|e_pointing| ≤ tol_rad``.

        Each iteration moves a hinge at most ``max_step`` [rad] (and ``velocity_limit · dt``
        when ``dt`` is set); a step that does not reduce the scaled task error is halved along
        its direction (backtracking), so far targets are approached without overshooting into
        a joint-limit corner.  It stops unconverged after ``max_iterations`` or when no shorter
        step descends (a local minimum: unreachable target, or one hidden behind limits).  ``orientation_error_rad`` of the result is the pointing angle θ.
        """
        q = self._vec(q, self.model.dof, "q").copy()
        z = self._axis(z_exit_des)
        cap = np.full(self.model.dof, float(max_step))
        if self.dt is not None:
            cap = np.minimum(cap, self.model.velocity_limit * self.dt)
        trust = 1.0  # fraction of cap allowed this iteration (backtracking)
        e = self.task_error(q, p_exit_des, z, deployed)
        cost = float(np.linalg.norm(self._scale * e))
        for it in range(max_iterations + 1):
            ep, eo = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
            if ep <= tol_m and eo <= tol_rad:
                return IkResult(q, True, it, ep, eo)
            if it == max_iterations:
                break
            # a step that does not reduce |scaled e| is retried shorter along the same direction
            for _ in range(30):
                q_try = self.step(q, p_exit_des, z, deployed, cap * trust)
                e_try = self.task_error(q_try, p_exit_des, z, deployed)
                cost_try = float(np.linalg.norm(self._scale * e_try))
                if cost_try < cost:
                    break
                trust = 0.5 * min(trust, float(np.max(np.abs(q_try - q) / cap)))
            else:
                break  # no descent left: a local minimum or a limit
            q, e, cost = q_try, e_try, cost_try
            trust = min(1.0, 2.0 * trust)
        ep, eo = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
        return IkResult(q, False, it, ep, eo)
