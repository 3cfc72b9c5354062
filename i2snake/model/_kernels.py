"""The model's per-call input check, compiled with numba (``cache=True``): one loop instead of
``np.all(np.isfinite(q))`` (two numpy calls, a few µs at this size) on every forward
kinematics call of the control loop."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def all_finite(v):  # pragma: no cover - compiled
    """True if every element of the array ``v`` (any shape) is finite (no NaN, no ±inf)."""
    for x in v.flat:
        if not math.isfinite(x):
            return False
    return True
