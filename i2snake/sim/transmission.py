"""The simulated snake transmission: motors → capstans → tendons → section angles.

Pipeline per motor (all 7, in motor order ``roll, proximal_A … distal_B``)::

    φ_motor ──capstan──▶ x = R_c·φ          tendon displacement at the capstan [m]
            ──backlash─▶ y ∈ [x − b/2, x + b/2]  (play b = backlash + elongation)
            ──stretch──▶ y_eff = y − c·T     (tension T from the joints' load, compliance c)
            ──map──────▶ q = sections_from_motors(y_eff / R_c)   section angles [rad]

``sections_from_motors`` / ``motors_from_sections`` are one injectable pair of functions,
chosen by the scene's ``transmission.routing``:

* ``decoupled`` (default, :func:`diagonal_map`): the capstan ratio
  ``k = actuation_radius / capstan_radius`` per section DOF and
  ``roll_pulley_radius / capstan_radius`` for the roll — each motor turns its own DOF, as the
  real drives' per-axis ``counts_per_rad`` assume (tendons routed so that the sections do not
  pull on each other).
* ``tendons`` (:func:`tendon_map`): the routed-tendon model of :mod:`i2snake.model.tendons`,
  whose distal tendons cross the proximal joints and whose holes are turned by the section
  offsets.  It is *not* a refinement of the diagonal map: at the straight snake its Jacobian
  ∂φ/∂q has 1.76 (not 1.8) on the proximal and distal diagonal, ±0.37 between the planes, and
  every distal motor follows the proximal joints — the diagonal command for a 46° proximal
  bend would also bend the middle section back by 45° on such a snake.

The world and the controllers running on it share ``World.capstan_map``, so either routing is
consistent end to end in the simulator.

The motor-side torque follows from the joint torques by virtual work,
``τ_motor = (∂q/∂φ)ᵀ τ_q``, and the tension is ``T = τ_motor / R_c``.

Everything named ``ground_truth_*`` is simulator-only truth; controllers never read it.
Pure numpy: no PyBullet here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from itertools import product

import numpy as np
from numba import njit

from i2snake.config.platform import Snake
from i2snake.config.scene import Transmission
from i2snake.errors import I2SnakeError

SectionMap = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class CapstanMap:
    """A pair of maps between motor angles φ (7) [rad] and section angles q (7) [rad].

    ``sections_jacobian(φ)`` (∂q/∂φ, 7×7) is optional: without it a central difference of
    ``sections_from_motors`` is used.
    """

    motors_from_sections: SectionMap
    sections_from_motors: SectionMap
    sections_jacobian: Callable[[np.ndarray], np.ndarray] | None = None
    ratio: np.ndarray | None = None  # set when the map is the diagonal φ = ratio ⊙ q

    def jacobian(self, phi: np.ndarray) -> np.ndarray:
        """``∂q/∂φ`` (7×7) at ``phi``: ``sections_jacobian`` if given, else a central
        difference of ``sections_from_motors``."""
        phi = np.asarray(phi, dtype=float)
        if self.sections_jacobian is not None:
            return self.sections_jacobian(phi)
        h = 1e-6
        J = np.empty((7, 7))
        for i in range(7):
            d = np.zeros(7)
            d[i] = h
            J[:, i] = (self.sections_from_motors(phi + d) - self.sections_from_motors(phi - d)) / (
                2 * h
            )
        return J


def diagonal_ratio(snake: Snake) -> np.ndarray:
    """Nominal motor-angle / section-angle ratio per DOF (the platform's capstan ratios)."""
    t = snake.tendons
    k = np.full(7, t.actuation_radius / t.capstan_radius)
    k[0] = t.roll_pulley_radius / t.capstan_radius
    return k


def diagonal_map(snake: Snake) -> CapstanMap:
    """``φ = k ⊙ q`` with :func:`diagonal_ratio` (routing ``decoupled``, the default)."""
    k = diagonal_ratio(snake)
    J = np.diag(1.0 / k)
    return CapstanMap(
        lambda q: np.asarray(q, dtype=float) * k,
        lambda phi: np.asarray(phi, dtype=float) / k,
        lambda phi: J,
        ratio=k,
    )


def tendon_map(snake: Snake) -> CapstanMap:
    """The motor ↔ section map of the routed tendons (:class:`~i2snake.model.tendons.
    TendonModel`): φ = φ(q) in closed form, q(φ) by Newton from the previous solution."""
    from i2snake.model.tendons import TendonModel

    tm = TendonModel(snake)
    last_phi, last_q = np.full(7, np.nan), np.zeros(7)  # the previous solution (warm start)

    def sections(phi: np.ndarray) -> np.ndarray:
        phi = np.asarray(phi, dtype=float)
        if not np.array_equal(phi, last_phi):
            try:
                q = tm.section_angles(phi, q0=last_q)
            except I2SnakeError:  # far from the last solution (a reset): start from straight
                q = tm.section_angles(phi)
            last_phi[:], last_q[:] = phi, q
        return last_q.copy()

    def jacobian(phi: np.ndarray) -> np.ndarray:
        return np.linalg.inv(tm.motor_jacobian(sections(phi)))

    return CapstanMap(tm.motor_angles, sections, jacobian)


def capstan_map_for(snake: Snake, routing: str) -> CapstanMap:
    """The map of a scene's ``transmission.routing`` (``decoupled`` or ``tendons``)."""
    if routing == "tendons":
        return tendon_map(snake)
    return diagonal_map(snake)


def motor_limits(
    snake: Snake, cmap: CapstanMap, lower: np.ndarray, upper: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A box of motor angles covering the section-angle box (exact for a diagonal map; the
    corner envelope for a coupled one)."""
    corners = np.array(
        [
            cmap.motors_from_sections(np.where(np.array(c), upper, lower))
            for c in product((0, 1), repeat=7)
        ]
    )
    return corners.min(axis=0), corners.max(axis=0)


@njit(cache=True)
def _diagonal_step(
    x, tau_q, move, half, ratio, R, compliance, alpha, y, motor_torque, q_out
):  # pragma: no cover - compiled
    """One step of the 7 transmissions for a diagonal capstan map (``move``: the tendons'
    play is updated from the capstan displacements ``x``, else only the load)."""
    for i in range(7):
        if move:
            y[i] = min(max(y[i], x[i] - half[i]), x[i] + half[i])
        motor_torque[i] += alpha * (tau_q[i] / ratio[i] - motor_torque[i])
        q_out[i] = (y[i] - compliance[i] * motor_torque[i] / R) / R / ratio[i]


@njit(cache=True)
def _diagonal_targets_step(
    update,
    moving,
    targets_moving,
    phi,
    tau,
    snake_idx,
    Cb,
    x,
    y,
    motor_torque,
    half,
    ratio,
    R,
    compliance,
    alpha,
    q_sec,
    lo,
    hi,
    section_target,
    q_target,
    v_target,
    q_kin,
    dt,
):  # pragma: no cover - compiled
    """One physics step of the diagonal transmission and of the snake's joint targets: the
    arithmetic of :meth:`TendonTransmission.update` (or ``load``) followed by the world's
    ``_apply_snake_targets``, in one call.  ``Cb`` maps the 7 sections to the half joints
    ``snake_idx`` of the full joint vectors ``tau``, ``q_target``, ``v_target``; returns
    whether the targets are moving."""
    nh, ns = Cb.shape
    tau_q = np.empty(ns)  # the joints' torques on the sections: τ_q = Cbᵀ τ_half
    for k in range(ns):
        acc = 0.0
        for j in range(nh):
            acc += Cb[j, k] * tau[snake_idx[j]]
        tau_q[k] = acc
    if update:
        for i in range(ns):
            x[i] = R * phi[i]
    _diagonal_step(x, tau_q, update, half, ratio, R, compliance, alpha, y, motor_torque, q_sec)
    if update:
        for i in range(ns):
            section_target[i] = min(max(q_sec[i], lo[i]), hi[i])
        for j in range(nh):
            acc = 0.0
            for k in range(ns):
                acc += Cb[j, k] * section_target[k]
            q_target[snake_idx[j]] = acc
        if moving or targets_moving:
            rate = np.empty(ns)
            for i in range(ns):
                qk = min(max(y[i] / R / ratio[i], lo[i]), hi[i])
                rate[i] = (qk - q_kin[i]) / dt
                q_kin[i] = qk
            for j in range(nh):
                acc = 0.0
                if moving:
                    for k in range(ns):
                        acc += Cb[j, k] * rate[k]
                v_target[snake_idx[j]] = acc
        targets_moving = moving
    if not moving and targets_moving:  # the motors stopped: the targets are at rest
        for j in range(nh):
            v_target[snake_idx[j]] = 0.0
        targets_moving = False
    return targets_moving


class TendonTransmission:
    """State and update of the 7 tendon transmissions (pure; stepped by the world).

    Args:
        snake: Platform snake configuration (capstan radius).
        params: The scene's transmission section (ground truth).
        cmap: The motor ↔ section map (default :func:`diagonal_map`).
        phi0: Initial motor angles [rad]; the tendons start taut and centred in their play.
    """

    def __init__(
        self,
        snake: Snake,
        params: Transmission,
        cmap: CapstanMap | None = None,
        phi0: np.ndarray | None = None,
    ) -> None:
        self.cmap = cmap or diagonal_map(snake)
        self.capstan_radius = snake.tendons.capstan_radius
        self.ground_truth_play = np.asarray(params.ground_truth_backlash) + np.asarray(
            params.ground_truth_elongation
        )
        self.ground_truth_compliance = np.asarray(params.ground_truth_compliance, dtype=float)
        self.tension_filter = params.tension_filter
        self.torque_constant = params.motor_torque_constant
        phi0 = np.zeros(7) if phi0 is None else np.asarray(phi0, dtype=float)
        self._x = self.capstan_radius * phi0  # capstan-side tendon displacement [m]
        self._y = self._x.copy()  # joint-side (after the play) [m]
        self._motor_torque = np.zeros(7)
        self._half_play = 0.5 * self.ground_truth_play
        self._ratio = (
            None if self.cmap.ratio is None else np.ascontiguousarray(self.cmap.ratio, dtype=float)
        )
        self._q = np.zeros(7)
        self.stretches = bool(np.any(self.ground_truth_compliance > 0))  # load moves the joints

    @property
    def _tension(self) -> np.ndarray:
        """Filtered tension difference of each antagonistic pair [N]."""
        return self._motor_torque / self.capstan_radius

    # -- stepping ------------------------------------------------------------------------
    def update(
        self, phi_motor: np.ndarray, joint_torque: np.ndarray | None, dt: float
    ) -> np.ndarray:
        """Advance by ``dt`` [s] with motor angles ``phi_motor`` [rad] and the section torques
        ``joint_torque`` (7) [N·m] the joints apply now; return the section-angle targets."""
        np.multiply(self.capstan_radius, np.asarray(phi_motor, dtype=float), out=self._x)
        if self._ratio is not None and joint_torque is not None:
            self._diagonal(joint_torque, dt, move=True)
            return self._q.copy()
        half = self._half_play
        self._y = np.clip(self._y, self._x - half, self._x + half)
        if joint_torque is not None:
            self.load(joint_torque, dt)
        y_eff = self._y - self.ground_truth_compliance * self._tension
        return self.cmap.sections_from_motors(y_eff / self.capstan_radius)

    def _diagonal(self, joint_torque: np.ndarray, dt: float, move: bool) -> None:
        """The diagonal map's step in one compiled call (the same arithmetic)."""
        _diagonal_step(
            self._x,
            np.asarray(joint_torque, dtype=float),
            move,
            self._half_play,
            self._ratio,
            self.capstan_radius,
            self.ground_truth_compliance,
            min(1.0, dt / self.tension_filter),
            self._y,
            self._motor_torque,
            self._q,
        )

    @property
    def compiled(self) -> bool:
        """True for a diagonal map, which :meth:`step_with_targets` steps in one compiled call."""
        return self._ratio is not None

    def step_with_targets(
        self,
        phi_motor: np.ndarray,
        moving: bool,
        targets_moving: bool,
        tau: np.ndarray,
        snake_idx: np.ndarray,
        Cb: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        section_target: np.ndarray,
        q_target: np.ndarray,
        v_target: np.ndarray,
        q_kinematic: np.ndarray,
        dt: float,
    ) -> bool:
        """The world's per-step tendon work for a diagonal map (:attr:`compiled`) in one call:
        the section torques ``Cbᵀ·tau[snake_idx]`` load the tendons; when the motors move
        (``moving``) or the tendons stretch, the transmission is stepped and the joint targets
        (``section_target``, ``q_target``/``v_target`` at ``snake_idx``, ``q_kinematic``) are
        updated in place.  Returns whether the targets are moving.  The same arithmetic as
        :meth:`update`/:meth:`load` and ``World._apply_snake_targets`` (tested against them)."""
        return _diagonal_targets_step(
            moving or self.stretches,
            moving,
            targets_moving,
            phi_motor,
            tau,
            snake_idx,
            Cb,
            self._x,
            self._y,
            self._motor_torque,
            self._half_play,
            self._ratio,
            self.capstan_radius,
            self.ground_truth_compliance,
            min(1.0, dt / self.tension_filter),
            self._q,
            lo,
            hi,
            section_target,
            q_target,
            v_target,
            q_kinematic,
            dt,
        )

    def kinematic_sections(self) -> np.ndarray:
        """Section angles the tendons' positions alone give (after the play, before the
        stretch): their rate is how fast the motors drive the joints."""
        if self._ratio is not None:
            return self._y / self.capstan_radius / self._ratio
        return self.cmap.sections_from_motors(self._y / self.capstan_radius)

    def load(self, joint_torque: np.ndarray, dt: float) -> None:
        """Update the (filtered) tendon tension from the section torques [N·m] over ``dt``."""
        if self._ratio is not None:
            self._diagonal(joint_torque, dt, move=False)
            return
        tau_m = self.motor_torque_from_section_torque(joint_torque)
        alpha = min(1.0, dt / self.tension_filter)
        self._motor_torque += alpha * (tau_m - self._motor_torque)

    def motor_torque_from_section_torque(self, tau_q: np.ndarray) -> np.ndarray:
        """``τ_motor = (∂q/∂φ)ᵀ τ_q`` at the current effective motor angle [N·m]."""
        phi = self._y / self.capstan_radius
        return self.cmap.jacobian(phi).T @ np.asarray(tau_q, dtype=float)

    # -- measurements (what the motor drive sees) -----------------------------------------
    @property
    def motor_current(self) -> np.ndarray:
        """Motor currents [A] from the load torque on each capstan."""
        return self._motor_torque / self.torque_constant

    # -- ground truth (simulator only) ----------------------------------------------------
    @property
    def ground_truth_tension(self) -> np.ndarray:
        """Filtered tension difference of each antagonistic pair [N]."""
        return self._tension.copy()

    @property
    def ground_truth_play_position(self) -> np.ndarray:
        """Position of the tendon inside its play, −1 (at the lower stop) … +1 [1]."""
        half = 0.5 * self.ground_truth_play
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(half > 0, (self._y - self._x) / np.where(half > 0, half, 1.0), 0.0)
        return r
