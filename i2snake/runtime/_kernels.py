"""The runtime tick's small vector checks, compiled with numba (``cache=True``).

Each replaces a handful of numpy calls on 4×4 / 7-vectors (each a few µs of call overhead at
this size) by one loop with the same arithmetic in the same order, so the results are the
same to the last bit where the operations are elementwise (the limits), and agree to rounding
where numpy would have summed (a 3-vector norm, a trace).
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def limit_step(q_new, q_old, lo, hi, vmax, dt, out):  # pragma: no cover - compiled
    """``out = q_old + clip(clip(q_new, lo, hi) − q_old, ±vmax·dt)``; True if a position
    limit clipped ``q_new`` by more than 1 nm/nrad (NaN propagates as with numpy)."""
    clipped = False
    for i in range(q_new.shape[0]):
        q = q_new[i]
        c = q
        if c < lo[i]:
            c = lo[i]
        if c > hi[i]:
            c = hi[i]
        if abs(c - q) > 1e-9:
            clipped = True
        dq = vmax[i] * dt
        d = c - q_old[i]
        if d < -dq:
            d = -dq
        if d > dq:
            d = dq
        out[i] = q_old[i] + d
    return clipped


@njit(cache=True)
def se3_translation_limit(T_from, T_to, max_dp, cos_max_dr, out):  # pragma: no cover
    """``out = T_to`` with its translation pulled back to ≤ ``max_dp`` from ``T_from``.

    Returns 0 if the poses are equal (``out`` is a copy), 1 if the rotation step is within
    ``acos(cos_max_dr)``, 2 if the caller must limit the rotation too.
    """
    same = True
    for i in range(4):
        for j in range(4):
            out[i, j] = T_to[i, j]
            if T_to[i, j] != T_from[i, j]:
                same = False
    if same:
        return 0
    d0 = T_to[0, 3] - T_from[0, 3]
    d1 = T_to[1, 3] - T_from[1, 3]
    d2 = T_to[2, 3] - T_from[2, 3]
    n = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if n > max_dp:
        s = max_dp / n
        out[0, 3] = T_from[0, 3] + d0 * s
        out[1, 3] = T_from[1, 3] + d1 * s
        out[2, 3] = T_from[2, 3] + d2 * s
    tr = 0.0  # trace(R_to · R_fromᵀ)
    for i in range(3):
        for k in range(3):
            tr += T_to[i, k] * T_from[i, k]
    return 2 if 0.5 * (tr - 1.0) < cos_max_dr else 1


@njit(cache=True)
def beyond_range(force, torque, force_range, torque_range):  # pragma: no cover - compiled
    """True if a force [N] or torque [N·m] component is at or beyond its range (3 each)."""
    for i in range(3):
        if abs(force[i]) >= force_range[i] or abs(torque[i]) >= torque_range[i]:
            return True
    return False
