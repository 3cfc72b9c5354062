"""The runtime tick's small vector checks, compiled with numba (``cache=True``).

Each replaces a handful of numpy calls on 4×4 / 7-vectors (each a few µs of call overhead at
this size) by one loop with the same arithmetic in the same order, so the results are the
same to the last bit where the operations are elementwise (the limits), and agree to rounding
where numpy would have summed (a 3-vector norm, a trace).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from i2snake.control._kernels import zoh_indices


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
def handle_wrenches(
    T_world_base, T_base_ft, T_base_world, w_ft, m, mg_world, com_ft, w_world, f_base
):  # pragma: no cover
    """The handle's wrench samples, measured in the F/T frame (the first ``m`` rows of
    ``w_ft``, k×6), in world and arm-base axes, the payload's weight taken out: rows of
    ``w_world = (R·force − mg, R·torque − (R·c) × mg)`` (k×6) with ``R`` the rotation of
    ``T_world_base·T_base_ft`` (F/T → world), ``mg = m·g`` the payload's weight in world axes
    (3) and ``c`` its centre of mass in the F/T frame (3), and of ``f_base = R_base_world·
    w_world[:3]`` (k×3) — the admittance's input and the null-space mode's, a tick's F/T
    samples rotated in one call (:mod:`i2snake.calibration.payload`)."""
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += T_world_base[i, k] * T_base_ft[k, j]
            R[i, j] = s
    # the weight's torque about the sensing origin, world axes: (R·c) × mg
    c0 = R[0, 0] * com_ft[0] + R[0, 1] * com_ft[1] + R[0, 2] * com_ft[2]
    c1 = R[1, 0] * com_ft[0] + R[1, 1] * com_ft[1] + R[1, 2] * com_ft[2]
    c2 = R[2, 0] * com_ft[0] + R[2, 1] * com_ft[1] + R[2, 2] * com_ft[2]
    tg0 = c1 * mg_world[2] - c2 * mg_world[1]
    tg1 = c2 * mg_world[0] - c0 * mg_world[2]
    tg2 = c0 * mg_world[1] - c1 * mg_world[0]
    for r in range(m):
        for i in range(3):
            sf = 0.0
            st = 0.0
            for k in range(3):
                sf += R[i, k] * w_ft[r, k]
                st += R[i, k] * w_ft[r, 3 + k]
            w_world[r, i] = sf - mg_world[i]
            w_world[r, 3 + i] = st
        w_world[r, 3] -= tg0
        w_world[r, 4] -= tg1
        w_world[r, 5] -= tg2
        for i in range(3):
            s = 0.0
            for k in range(3):
                s += T_base_world[i, k] * w_world[r, k]
            f_base[r, i] = s


@njit(cache=True)
def first_beyond_range(w, a, b, flags, force_range, torque_range):  # pragma: no cover
    """The first of rows ``a…b−1`` of ``w`` (k×6) whose sample is flagged (``flags[r − a]``)
    or has a force [N] or torque [N·m] component at or beyond its range, or −1."""
    for r in range(a, b):
        if flags[r - a]:
            return r
        for i in range(3):
            if abs(w[r, i]) >= force_range[i] or abs(w[r, 3 + i]) >= torque_range[i]:
                return r
    return -1


@njit(cache=True)
def held_mean(t_samples, m, t_end, dt, n, x, out):  # pragma: no cover - compiled
    """The mean over ``n`` steps of ``dt`` ending at ``t_end`` of the zero-order-held samples
    ``x`` (first ``m`` rows; k×c, times ``t_samples``): the tick's input integral over its
    length, as the admittance's steps see it (sample 0 held before its own time)."""
    c = x.shape[1]
    idx = np.empty(n, dtype=np.int64)
    zoh_indices(t_samples[:m], t_end, dt, idx)
    for q in range(c):
        out[q] = 0.0
    for j in range(n):
        for q in range(c):
            out[q] += x[idx[j], q]
    for q in range(c):
        out[q] /= n


@njit(cache=True)
def clip_rate_range(x, prev, vmax, period, lo, hi, out):  # pragma: no cover - compiled
    """``out = clip(clip(x, prev − vmax·period, prev + vmax·period), lo, hi)`` elementwise,
    the same operations as numpy's (NaN propagates)."""
    for i in range(x.shape[0]):
        d = vmax[i] * period
        v = x[i]
        if v == v:
            v = max(v, prev[i] - d)
            v = min(v, prev[i] + d)
            v = max(v, lo[i])
            v = min(v, hi[i])
        out[i] = v


@njit(cache=True)
def append_clipped(q, g, lo, hi, out):  # pragma: no cover - compiled
    """``out = clip(append(q, g), lo, hi)`` (``len(q) + 1`` values; NaN propagates)."""
    n = q.shape[0]
    for i in range(n + 1):
        v = q[i] if i < n else g
        if v == v:
            v = min(max(v, lo[i]), hi[i])
        out[i] = v


@njit(cache=True)
def distance3(a, b):  # pragma: no cover - compiled
    """``|a − b|`` of two 3-vectors [m] (the evaluation's distances, without numpy's norm)."""
    d0, d1, d2 = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@njit(cache=True)
def world_distance(T, p, p0):  # pragma: no cover - compiled
    """``|T·p − p0|``: the point ``p`` (3) moved by the pose ``T`` (4×4), its distance to
    ``p0`` (3)."""
    s = 0.0
    for i in range(3):
        x = T[i, 0] * p[0] + T[i, 1] * p[1] + T[i, 2] * p[2] + T[i, 3] - p0[i]
        s += x * x
    return math.sqrt(s)
