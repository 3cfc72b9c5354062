"""The tip-pose measurement used by the tendon calibration: a small backend role.

In sim, a tip pose sensor (the simulated snake's real tip frame, with noise); on the robot, an
EM sensor on the tip streamed through OpenIGTLink.  Either reports the tip's pose in the snake
base frame, or, if it can, the measured joint angles directly.  It is not in
``i2snake/backends/base.py`` yet; it follows the same shape (public ``read()`` with the shared
checks, private ``_read()`` hook, ``now()``, idempotent ``close()``).

A tip pose is turned into one DOF's angle by :func:`joint_angle_from_tip_pose`: during a
sweep only that DOF moves, so the pose lies on a one-parameter curve of the forward kinematics
and a 1-D Gauss–Newton on the pose error (position [m] plus orientation [rad] × a length
scale) recovers the angle.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from i2snake.backends.base import Backend, DeviceFault
from i2snake.errors import InvalidInput


@dataclass(frozen=True)
class TipMeasurement:
    """One measurement of the snake's tip.

    Attributes:
        t: Time on the backend clock [s].
        T_base_tip: 4×4 pose of the tip in the snake base frame [m], or ``None``.
        q: Measured joint angles (7, the snake's actuated order) [rad], or ``None``.
        valid: False when the sensor lost the tip (out of range, occluded).
    """

    t: float
    T_base_tip: np.ndarray | None = None
    q: np.ndarray | None = None
    valid: bool = True


class PoseSensor(Backend):
    """Measures the snake tip: its pose in the snake base frame, or the joint angles."""

    role = "pose_sensor"

    def read(self) -> TipMeasurement:
        """The newest measurement (freshness and shape checked)."""
        self._ensure_open()
        m = self._read()
        self._check_fresh(m.t)
        if m.T_base_tip is None and m.q is None:
            raise DeviceFault(f"{self.name}: a measurement needs a tip pose or joint angles")
        if m.T_base_tip is not None:
            T = np.asarray(m.T_base_tip, dtype=float)
            if T.shape != (4, 4):
                raise DeviceFault(f"{self.name}: tip pose must be 4×4, got {T.shape}")
            if m.valid and np.all(np.isfinite(T)):
                R = T[:3, :3]
                if np.abs(R.T @ R - np.eye(3)).max() > 1e-6:
                    raise DeviceFault(f"{self.name}: tip rotation is not orthonormal")
        return m

    @abc.abstractmethod
    def _read(self) -> TipMeasurement:
        """Hook: the newest measurement."""


def joint_angle_from_tip_pose(
    snake,
    q_ref: np.ndarray,
    index: int,
    T_base_tip: np.ndarray,
    *,
    guess: float | None = None,
    length_scale: float = 0.05,
    iterations: int = 20,
    tol: float = 1e-10,
) -> float:
    """The angle of DOF ``index`` that puts the tip at ``T_base_tip``, others at ``q_ref``.

    Args:
        snake: A :class:`~i2snake.model.snake.SnakeModel`.
        q_ref: The other DOFs' angles (7) [rad].
        index: Which DOF moves (position in the snake's actuated order).
        T_base_tip: Measured tip pose in the snake base frame (4×4) [m].
        guess: Starting angle [rad] (default ``q_ref[index]``).
        length_scale: Weight of orientation errors against position errors [m/rad].
        iterations: Largest number of Gauss–Newton steps.
        tol: Stop when a step is smaller than this [rad].

    Returns:
        The angle [rad]; NaN if the pose is not finite.
    """
    T_meas = np.asarray(T_base_tip, dtype=float)
    if T_meas.shape != (4, 4):
        raise InvalidInput(f"tip pose must be 4×4, got {T_meas.shape}")
    if not np.all(np.isfinite(T_meas)):
        return math.nan
    q = np.asarray(q_ref, dtype=float).copy()
    q[index] = q[index] if guess is None else float(guess)
    M_meas = pin.SE3(T_meas[:3, :3], T_meas[:3, 3])
    w = np.array([1.0, 1.0, 1.0, length_scale, length_scale, length_scale])
    for _ in range(iterations):
        T = snake.frame_pose(q, "tip")
        M = pin.SE3(T[:3, :3], T[:3, 3])
        err = pin.log6(M.actInv(M_meas)).vector  # tip → measured, in the tip frame
        j = snake.jacobian(q, "tip", "local")[:, index]
        jw = w * j
        den = float(jw @ jw)
        if den < 1e-18:
            break
        dq = float(jw @ (w * err)) / den
        q[index] += dq
        if abs(dq) < tol:
            break
    return float(q[index])
