"""The joint-command check of :class:`~i2snake.backends.base.JointActuators`, compiled with
numba (``cache=True``): one loop instead of five numpy calls on a 7-vector, every tick."""

from __future__ import annotations

import math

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
