"""The shared checks of :mod:`i2snake.backends.base` that run every tick, compiled with numba
(``cache=True``): the joint command of ``JointActuators``, the wrench (and the block of wrench
samples) of ``ForceSensor`` and the pose of ``Master`` — each one loop instead of a handful of
numpy calls on a 6- or 7-vector or a 4×4 matrix (each a few µs of call overhead at this size)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def check_joint_command(q, lower_tol, upper_tol, last, has_last, step_max):  # pragma: no cover
    """First problem of a joint command, as ``(code, index)``: 0 none, 1 not finite,
    2 outside the limits, 3 a step beyond ``step_max`` from ``last`` (in that priority)."""
    n = q.shape[0]
    for i in range(n):
        if not math.isfinite(q[i]):
            return 1, i
    for i in range(n):
        if q[i] < lower_tol[i] or q[i] > upper_tol[i]:
            return 2, i
    if has_last:
        for i in range(n):
            if abs(q[i] - last[i]) > step_max[i]:
                return 3, i
    return 0, -1


@njit(cache=True)
def debias_wrench(force, torque, bias, out):  # pragma: no cover - compiled
    """``out = (force, torque) − bias`` (6); True if every component is finite."""
    finite = True
    for i in range(3):
        out[i] = force[i] - bias[i]
        out[3 + i] = torque[i] - bias[3 + i]
    for i in range(6):
        if not math.isfinite(out[i]):
            finite = False
    return finite


@njit(cache=True)
def check_block(t, raw, bias, last, max_samples):  # pragma: no cover - compiled
    """The shared checks of a block of F/T samples (times ``t`` n, wrenches ``raw`` n×6):
    ``(code, first, start, out)``.  ``first``: the first sample after ``last`` [s]; ``start``:
    the first returned (the newest ``max_samples`` of those); ``out``: rows ``start…`` minus
    ``bias``.  ``code`` 0 ok, −1 times not finite and increasing, else 1 + the row (of
    ``out``) with a non-finite component."""
    n = t.shape[0]
    for i in range(n):
        if not math.isfinite(t[i]) or (i > 0 and t[i] <= t[i - 1]):
            return -1, 0, 0, np.empty((0, 6))
    first = n
    for i in range(n):
        if t[i] > last:
            first = i
            break
    start = max(first, n - max_samples)
    out = np.empty((n - start, 6))
    code = 0
    for k in range(n - start):
        for i in range(6):
            v = raw[start + k, i] - bias[i]
            out[k, i] = v
            if code == 0 and not math.isfinite(v):
                code = 1 + k
    return code, first, start, out


@njit(cache=True)
def check_pose(T, tol):  # pragma: no cover - compiled
    """A 4×4 pose's problem: 0 none, 1 a non-finite element, 2 a rotation block whose
    ``|RᵀR − I|`` exceeds ``tol`` somewhere (in that priority)."""
    for i in range(4):
        for j in range(4):
            if not math.isfinite(T[i, j]):
                return 1
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += T[k, i] * T[k, j]
            if abs(s - (1.0 if i == j else 0.0)) > tol:
                return 2
    return 0


def warm_up() -> None:
    """Load the checks' compiled code (numba loads it from its cache at the first call, a few
    ms each): a controller calls this before its loop, not in its first tick."""
    z3, z7 = np.zeros(3), np.zeros(7)
    check_joint_command(z7, z7 - 1.0, z7 + 1.0, z7, True, z7 + 1.0)
    debias_wrench(z3, z3, np.zeros(6), np.empty(6))
    check_block(np.arange(2.0), np.zeros((2, 6)), np.zeros(6), -1.0, 8)
    check_pose(np.eye(4), 1e-6)
