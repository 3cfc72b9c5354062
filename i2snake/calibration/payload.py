"""The load the F/T sensor carries: its weight in the sensor frame, and its mass and centre of
mass identified from readings at rest at several orientations.

Whatever is mounted past the sensor hangs on it.  In the paper's placement that is the handle
alone ("due to the specific placement of the sensor, the i²Snake's weight does not affect the
force measurement"); a mount that puts the motor unit or the snake past the sensor adds
theirs.  A single tare (``run_on_robot``) removes that weight only in the orientation it is taken
in: once the hands-on mode turns the handle, the weight's direction in the sensor frame
changes and reads as a push on the handle, which the admittance follows.  With ``m`` the
payload's mass, ``c`` its centre of mass (sensor frame) and ``g`` gravity in the frame ``R``
is given in (``R``: that frame ← sensor)::

    F = m·Rᵀg          τ = c × F = m·(c × Rᵀg)

A reading at rest is ``w = (F, τ) + b`` with ``b`` the sensor's bias.  Both are linear in the
ten unknowns ``x = (m, m·c, b_F, b_τ)``::

    F = (Rᵀg)·m + b_F          τ = −[Rᵀg]×·(m·c) + b_τ

so K readings give 6K linear equations, solved by least squares.  They determine ``x`` when
gravity takes at least three different directions in the sensor frame (two separate ``m``
from ``b_F`` but leave ``m·c`` unknown along their difference).  The fit reports the
residual's RMS and each parameter's standard uncertainty from it.  A mass within three of its
standard uncertainties of zero is an empty sensor (m = 0, no centre of mass, the bias the mean
reading); one far below zero is a sensor frame or gravity of the wrong sign, and an error.  (The
standard method of
payload identification with a wrist sensor, e.g. Kubus, Kröger & Wahl 2008, restricted to
the static case.)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from i2snake.calibration.errors import CalibrationError
from i2snake.errors import InvalidInput

#: the smallest angle [rad] between gravity's directions in the sensor frame, over the poses,
#: for the fit to separate the centre of mass from the torque bias (well above sensor noise)
MIN_SPREAD = math.radians(10.0)

#: a fitted mass below zero by more than this many of its standard uncertainties (and by
#: more than :data:`NEGATIVE_MASS_FLOOR`) is not noise about an empty sensor: a wrong sensor
#: frame or gravity direction
NEGATIVE_MASS_SIGMAS = 5.0
NEGATIVE_MASS_FLOOR = 0.005  # [kg]
#: a fitted mass below this many of its standard uncertainties is an empty sensor: no mass,
#: and no centre of mass (the ratio of two noises, metres away, that the file refused)
EMPTY_MASS_SIGMAS = 3.0


def gravity_wrench(R: np.ndarray, mass: float, com: Sequence[float], g: Sequence[float]):
    """The payload's weight as the sensor reads it (6) [N, N·m], sensor frame.

    Args:
        R: Rotation from the sensor frame to the frame ``g`` is given in (3×3).
        mass: Payload mass [kg].
        com: Its centre of mass in the sensor frame [m].
        g: Gravity in ``R``'s frame [m/s²] (e.g. ``(0, 0, −9.81)`` in a z-up world).
    """
    F = mass * (np.asarray(R, dtype=float).T @ np.asarray(g, dtype=float))
    return np.concatenate([F, np.cross(np.asarray(com, dtype=float), F)])


def sensor_rotation(platform: Any, placement: Any) -> Callable[[np.ndarray], np.ndarray]:
    """``R(q_arm)``: the F/T sensor's rotation in the world (sensor → world, 3×3) with the
    arm at ``q_arm`` (7), by the arm model's forward kinematics on the placement's base."""
    from i2snake.model.chain import rpy_matrix
    from i2snake.model.iiwa import ArmModel

    arm = ArmModel(platform)
    R_wb = rpy_matrix(placement.arm_base.rpy)
    return lambda q: R_wb @ arm.frame_pose(np.asarray(q, dtype=float), "ft_sensor")[:3, :3]


def weigher(
    platform: Any, placement: Any, mass: float, com: Sequence[float], g: Sequence[float]
) -> Callable[[np.ndarray], np.ndarray]:
    """``weight(q_arm)``: what a payload of ``mass`` at ``com`` (sensor frame) weighs on the
    sensor with the arm at ``q_arm`` (6, sensor frame) [N, N·m], gravity ``g`` in the world."""
    R = sensor_rotation(platform, placement)
    c, gw = np.asarray(com, dtype=float), np.asarray(g, dtype=float)
    return lambda q: gravity_wrench(R(q), float(mass), c, gw)


@dataclass(frozen=True)
class PayloadFit:
    """The identified payload.

    Attributes:
        mass: [kg].
        com: Centre of mass, sensor frame [m].
        bias: The sensor's bias (fx … tz) [N, N·m] — the readings minus the weight.
        mass_std, com_std, bias_std: Standard uncertainties from the residual (mass 0: an
            empty sensor, whose com and com_std are 0, not defined).
        rms_residual: RMS of the force and of the torque residuals [N, N·m].
        spread: The largest angle between two of the gravity directions [rad].
        poses: Number of readings.
    """

    mass: float
    com: np.ndarray
    bias: np.ndarray
    mass_std: float
    com_std: np.ndarray
    bias_std: np.ndarray
    rms_residual: tuple[float, float]
    spread: float
    poses: int


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _spread(directions: np.ndarray) -> float:
    u = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    cos = np.clip(u @ u.T, -1.0, 1.0)
    return float(np.arccos(cos.min()))


def fit_payload(
    rotations: Sequence[np.ndarray], wrenches: np.ndarray, g: Sequence[float]
) -> PayloadFit:
    """Mass, centre of mass and bias from K readings at rest (module docstring).

    Args:
        rotations: K rotations, sensor frame → the frame of ``g`` (3×3 each).
        wrenches: The mean reading at each (K × 6) [N, N·m], raw (no bias removed), or with
            a bias removed (the result's ``bias`` is then the correction to it).
        g: Gravity [m/s²].

    Raises:
        CalibrationError: fewer than three poses, or gravity's directions in the sensor frame
            too close together to separate the centre of mass from the bias.
    """
    W = np.asarray(wrenches, dtype=float)
    Rs = [np.asarray(R, dtype=float) for R in rotations]
    g = np.asarray(g, dtype=float).reshape(3)
    if W.ndim != 2 or W.shape[1] != 6 or len(Rs) != W.shape[0]:
        raise InvalidInput(
            f"payload fit: expected K rotations and K×6 wrenches, got {len(Rs)} and {W.shape}"
        )
    if not (np.all(np.isfinite(W)) and all(np.all(np.isfinite(R)) for R in Rs)):
        raise InvalidInput("payload fit: rotations and wrenches must be finite")
    if not np.linalg.norm(g) > 0:
        raise InvalidInput("payload fit: gravity must not be zero")
    K = len(Rs)
    if K < 3:
        raise CalibrationError(f"the payload needs readings at 3 or more orientations, got {K}")
    gs = np.array([R.T @ g for R in Rs])  # gravity in the sensor frame, per pose
    spread = _spread(gs)
    if spread < MIN_SPREAD:
        raise CalibrationError(
            f"the poses turn the sensor by {math.degrees(spread):.1f}° at most, relative to "
            f"gravity: the payload needs {math.degrees(MIN_SPREAD):.0f}° or more"
        )
    A = np.zeros((6 * K, 10))  # x = (m, m·c, b_F, b_τ)
    for k, gk in enumerate(gs):
        r = 6 * k
        A[r : r + 3, 0] = gk
        A[r : r + 3, 4:7] = np.eye(3)
        A[r + 3 : r + 6, 1:4] = -_skew(gk)
        A[r + 3 : r + 6, 7:10] = np.eye(3)
    b = W.reshape(-1)
    sv = np.linalg.svd(A, compute_uv=False)
    if sv[-1] < 1e-9 * sv[0]:  # (three distinct directions always suffice; two never do)
        raise CalibrationError(
            "the poses leave the payload's centre of mass undetermined: gravity must take "
            "three or more different directions in the sensor frame"
        )
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = (b - A @ x).reshape(K, 6)
    dof = 6 * K - 10
    # residual variance per kind (force, torque); parameter covariance from the torque rows'
    # and the force rows' own variance (weighted by their kind)
    var_f = float((r[:, :3] ** 2).sum() / max(3 * K - 4, 1))
    var_t = float((r[:, 3:] ** 2).sum() / max(3 * K - 6, 1))
    wts = np.tile(np.r_[[1 / max(var_f, 1e-30)] * 3, [1 / max(var_t, 1e-30)] * 3], K)
    cov = np.linalg.pinv(A.T @ (A * wts[:, None])) if dof > 0 else np.full((10, 10), np.nan)
    std = np.sqrt(np.abs(np.diag(cov)))
    m = float(x[0])
    if -m > max(NEGATIVE_MASS_SIGMAS * std[0], NEGATIVE_MASS_FLOOR):
        raise CalibrationError(
            f"the readings fit a negative mass, {m:.4g} ± {std[0]:.2g} kg: the weight "
            "turns against the poses, so the sensor's frame (platform mount.ft_sensor) "
            "or gravity's direction is not the one the readings were taken in"
        )
    if m < EMPTY_MASS_SIGMAS * std[0] or m <= 1e-12:
        # nothing hangs on the sensor (a mass within its noise of zero, either side): the
        # bias is the mean reading, and m = 0, m·c = 0; the centre of mass is not defined
        # (com and com_std are 0)
        x = np.zeros(10)
        x[4:10] = W.mean(axis=0)
        r = (b - A @ x).reshape(K, 6)
        m = 0.0
        com, com_std = np.zeros(3), np.zeros(3)
    else:
        com = x[1:4] / m
        com_std = np.sqrt(std[1:4] ** 2 / m**2 + (com * std[0] / m) ** 2)  # c = (m·c)/m
    return PayloadFit(
        mass=m,
        com=com,
        bias=x[4:10].copy(),
        mass_std=float(std[0]),
        com_std=com_std,
        bias_std=std[4:10].copy(),
        rms_residual=(
            float(np.sqrt((r[:, :3] ** 2).mean())),
            float(np.sqrt((r[:, 3:] ** 2).mean())),
        ),
        spread=spread,
        poses=K,
    )
