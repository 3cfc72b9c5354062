"""Proximity culling: the phantom's contacts are only computed for links near its wall.

PyBullet runs the capsule–triangle narrow phase for every snake and instrument collider whose
box overlaps the phantom's, every step — and inside a lumen every box does.  That is about
100 µs of the 1 kHz step for the 13 vertebrae, in free space, where no contact can arise.

:class:`ProximityFilter` decides per collider, every few steps, whether the phantom's wall (or
an obstacle) is within reach, and leaves the collider's collision mask on only then:

* the *exact* distance from each collider (a capsule: segment + radius; a sphere; a box through
  the capsule that bounds it) to the collision mesh's triangles and the obstacle spheres, found
  through a uniform grid of the triangles (:func:`clearances`, compiled);
* a collider is **on** while that distance is below ``reach + 2·d + floor`` where ``d`` is how
  far the collider moved since the previous check (so it may move twice as fast before the
  next one) — ``reach`` defaults to 1 mm, far enough that a contact row Bullet would have built
  there is inactive below 1 m/s of approach (its speculative limit is ``distance / dt``);
* every collider is on at the start and after a teleport (:meth:`invalidate`).

So in free space the step skips the phantom's narrow phase, and near the wall the engine sees
exactly what it would have seen without the filter.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

DEFAULT_REACH = 0.001
"""[m] A collider closer than this to the wall (plus its motion allowance) collides."""

PERIOD = 20
"""Physics steps between two checks."""

MOTION_FLOOR = 0.0002
"""[m] Added to every collider's motion allowance."""

KNOWN_SLACK = 0.002
"""[m] Distances are measured this far beyond the reach, so that a collider that stays clear
is not measured again until it has moved that much."""


# -- geometry (compiled) -------------------------------------------------------------------------
@njit(cache=True)
def _closest_on_triangle(p, a, b, c, out):  # pragma: no cover - compiled
    """Closest point of triangle ``abc`` to ``p`` (Ericson, Real-Time Collision Detection
    §5.1.5), written into ``out``."""
    ab0, ab1, ab2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    ac0, ac1, ac2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    ap0, ap1, ap2 = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2
    d2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2
    if d1 <= 0.0 and d2 <= 0.0:
        out[0], out[1], out[2] = a[0], a[1], a[2]
        return
    bp0, bp1, bp2 = p[0] - b[0], p[1] - b[1], p[2] - b[2]
    d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2
    d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2
    if d3 >= 0.0 and d4 <= d3:
        out[0], out[1], out[2] = b[0], b[1], b[2]
        return
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        out[0], out[1], out[2] = a[0] + v * ab0, a[1] + v * ab1, a[2] + v * ab2
        return
    cp0, cp1, cp2 = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2
    d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2
    if d6 >= 0.0 and d5 <= d6:
        out[0], out[1], out[2] = c[0], c[1], c[2]
        return
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        out[0], out[1], out[2] = a[0] + w * ac0, a[1] + w * ac1, a[2] + w * ac2
        return
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        out[0] = b[0] + w * (c[0] - b[0])
        out[1] = b[1] + w * (c[1] - b[1])
        out[2] = b[2] + w * (c[2] - b[2])
        return
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    out[0] = a[0] + ab0 * v + ac0 * w
    out[1] = a[1] + ab1 * v + ac1 * w
    out[2] = a[2] + ab2 * v + ac2 * w


@njit(cache=True)
def _segment_segment_d2(p1, q1, p2, q2):  # pragma: no cover - compiled
    """Squared distance between segments ``p1q1`` and ``p2q2`` (Ericson §5.1.9)."""
    d10, d11, d12 = q1[0] - p1[0], q1[1] - p1[1], q1[2] - p1[2]
    d20, d21, d22 = q2[0] - p2[0], q2[1] - p2[1], q2[2] - p2[2]
    r0, r1, r2 = p1[0] - p2[0], p1[1] - p2[1], p1[2] - p2[2]
    a = d10 * d10 + d11 * d11 + d12 * d12
    e = d20 * d20 + d21 * d21 + d22 * d22
    f = d20 * r0 + d21 * r1 + d22 * r2
    eps = 1e-30
    if a <= eps and e <= eps:
        s = t = 0.0
    elif a <= eps:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = d10 * r0 + d11 * r1 + d12 * r2
        if e <= eps:
            t = 0.0
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = d10 * d20 + d11 * d21 + d12 * d22
            den = a * e - b * b
            s = min(max((b * f - c * e) / den, 0.0), 1.0) if den > eps else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    x0 = p1[0] + d10 * s - (p2[0] + d20 * t)
    x1 = p1[1] + d11 * s - (p2[1] + d21 * t)
    x2 = p1[2] + d12 * s - (p2[2] + d22 * t)
    return x0 * x0 + x1 * x1 + x2 * x2


@njit(cache=True)
def segment_triangle_distance(p, q, a, b, c, x, y):  # pragma: no cover - compiled
    """Exact distance between segment ``pq`` and triangle ``abc`` (0 if they cross); ``x``,
    ``y`` are scratch vectors (3)."""
    # does the segment cross the triangle? (signed plane distances, then the barycentric test)
    n0 = (b[1] - a[1]) * (c[2] - a[2]) - (b[2] - a[2]) * (c[1] - a[1])
    n1 = (b[2] - a[2]) * (c[0] - a[0]) - (b[0] - a[0]) * (c[2] - a[2])
    n2 = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    sp = n0 * (p[0] - a[0]) + n1 * (p[1] - a[1]) + n2 * (p[2] - a[2])
    sq = n0 * (q[0] - a[0]) + n1 * (q[1] - a[1]) + n2 * (q[2] - a[2])
    if (sp <= 0.0 <= sq or sq <= 0.0 <= sp) and sp != sq:
        t = sp / (sp - sq)
        x[0] = p[0] + t * (q[0] - p[0])
        x[1] = p[1] + t * (q[1] - p[1])
        x[2] = p[2] + t * (q[2] - p[2])
        _closest_on_triangle(x, a, b, c, y)
        if (x[0] - y[0]) ** 2 + (x[1] - y[1]) ** 2 + (x[2] - y[2]) ** 2 <= 1e-24:
            return 0.0
    _closest_on_triangle(p, a, b, c, x)
    best = (p[0] - x[0]) ** 2 + (p[1] - x[1]) ** 2 + (p[2] - x[2]) ** 2
    _closest_on_triangle(q, a, b, c, x)
    best = min(best, (q[0] - x[0]) ** 2 + (q[1] - x[1]) ** 2 + (q[2] - x[2]) ** 2)
    best = min(best, _segment_segment_d2(p, q, a, b))
    best = min(best, _segment_segment_d2(p, q, b, c))
    best = min(best, _segment_segment_d2(p, q, c, a))
    return math.sqrt(best)


@njit(cache=True)
def triangle_planes(V, F, out):  # pragma: no cover - compiled
    """Per triangle: unit normal, plane offset and box, ``(nx, ny, nz, d, lo xyz, hi xyz)``."""
    for t in range(F.shape[0]):
        a, b, c = V[F[t, 0]], V[F[t, 1]], V[F[t, 2]]
        n0 = (b[1] - a[1]) * (c[2] - a[2]) - (b[2] - a[2]) * (c[1] - a[1])
        n1 = (b[2] - a[2]) * (c[0] - a[0]) - (b[0] - a[0]) * (c[2] - a[2])
        n2 = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        m = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if m > 0.0:
            n0, n1, n2 = n0 / m, n1 / m, n2 / m
        out[t, 0], out[t, 1], out[t, 2] = n0, n1, n2
        out[t, 3] = n0 * a[0] + n1 * a[1] + n2 * a[2]
        for i in range(3):
            out[t, 4 + i] = min(a[i], b[i], c[i])
            out[t, 7 + i] = max(a[i], b[i], c[i])


@njit(cache=True)
def collider_segments(pos, quat, offset, axis, half, P, Q):  # pragma: no cover - compiled
    """Each collider's segment ``P[k]Q[k]`` in the world from its link's centre-of-mass frame
    (``pos``, unit quaternion ``quat`` = x, y, z, w)."""
    for k in range(pos.shape[0]):
        x, y, z, w = quat[k, 0], quat[k, 1], quat[k, 2], quat[k, 3]
        R = np.empty((3, 3))
        R[0, 0] = 1 - 2 * (y * y + z * z)
        R[0, 1] = 2 * (x * y - z * w)
        R[0, 2] = 2 * (x * z + y * w)
        R[1, 0] = 2 * (x * y + z * w)
        R[1, 1] = 1 - 2 * (x * x + z * z)
        R[1, 2] = 2 * (y * z - x * w)
        R[2, 0] = 2 * (x * z - y * w)
        R[2, 1] = 2 * (y * z + x * w)
        R[2, 2] = 1 - 2 * (x * x + y * y)
        for i in range(3):
            c = pos[k, i]
            a = 0.0
            for j in range(3):
                c += R[i, j] * offset[k, j]
                a += R[i, j] * axis[k, j]
            P[k, i] = c - a * half[k]
            Q[k, i] = c + a * half[k]


@njit(cache=True)
def _clearance(
    p, q, r, cap, V, F, planes, origin, cell, dims, start, items, spheres, stamp, lo, hi, x, y
):  # pragma: no cover - compiled
    """Distance from the capsule ``(p, q, r)`` to the mesh and the spheres, or ``cap`` when
    nothing is nearer (see :func:`clearances`)."""
    best = cap
    reach = cap + r
    for i in range(3):
        x[i] = min(p[i], q[i]) - reach  # the query box, low corner
        y[i] = max(p[i], q[i]) + reach  # and high corner
        lo[i] = max(0, math.floor((x[i] - origin[i]) / cell))
        hi[i] = min(dims[i] - 1, math.floor((y[i] - origin[i]) / cell))
    x0, x1, x2, y0, y1, y2 = x[0], x[1], x[2], y[0], y[1], y[2]
    tag = stamp[-1] + 1
    stamp[-1] = tag
    for ix in range(lo[0], hi[0] + 1):
        for iy in range(lo[1], hi[1] + 1):
            for iz in range(lo[2], hi[2] + 1):
                ci = (ix * dims[1] + iy) * dims[2] + iz
                for j in range(start[ci], start[ci + 1]):
                    t = items[j]
                    if stamp[t] == tag:
                        continue
                    stamp[t] = tag
                    pl = planes[t]
                    if pl[4] > y0 or pl[7] < x0 or pl[5] > y1 or pl[8] < x1:
                        continue
                    if pl[6] > y2 or pl[9] < x2:
                        continue
                    sp = pl[0] * p[0] + pl[1] * p[1] + pl[2] * p[2] - pl[3]
                    sq = pl[0] * q[0] + pl[1] * q[1] + pl[2] * q[2] - pl[3]
                    if sp * sq > 0.0 and min(abs(sp), abs(sq)) - r >= best:
                        continue  # the triangle's plane alone is farther than the best so far
                    d = segment_triangle_distance(p, q, V[F[t, 0]], V[F[t, 1]], V[F[t, 2]], x, y)
                    best = min(best, d - r)  # (x, y were scratch: the box is in x0…y2)
    for s in range(spheres.shape[0]):
        c = spheres[s, :3]
        d = math.sqrt(_segment_segment_d2(p, q, c, c)) - r - spheres[s, 3]
        best = min(best, d)
    return best


@njit(cache=True)
def clearances(
    P, Q, R, cap, V, F, planes, origin, cell, dims, start, items, spheres, stamp, out
):  # pragma: no cover - compiled
    """For each collider k (segment ``P[k]Q[k]``, radius ``R[k]``): its distance to the mesh
    ``(V, F)`` and the ``spheres`` (rows ``x, y, z, r``), exact where below ``cap[k]``;
    ``out[k]`` is that distance, or ``cap[k]`` when nothing is nearer.  The triangles are
    looked up in a grid (``origin``, ``cell``, ``dims``; cell ``i`` lists
    ``items[start[i]:start[i+1]]``) and rejected by their boxes and planes (``planes``, from
    :func:`triangle_planes`) before the exact test; ``stamp`` (one int per triangle, and the
    counter last) avoids testing a triangle twice."""
    lo, hi = np.empty(3, np.int64), np.empty(3, np.int64)
    x, y = np.empty(3), np.empty(3)
    for k in range(P.shape[0]):
        out[k] = _clearance(
            P[k], Q[k], R[k], cap[k], V, F, planes, origin, cell, dims, start, items, spheres,
            stamp, lo, hi, x, y,
        )  # fmt: skip


@njit(cache=True)
def proximity_check(
    states,
    offset,
    axis,
    half,
    R,
    reach,
    fallback,
    P,
    Q,
    prev,
    known,
    travelled,
    V,
    F,
    planes,
    origin,
    cell,
    dims,
    start,
    items,
    spheres,
    stamp,
    on,
):  # pragma: no cover - compiled
    """One check of every collider from its link's centre-of-mass state (rows ``x, y, z, qx,
    qy, qz, qw``): ``on[k]`` whether it is within ``reach + 2·moved + MOTION_FLOOR`` of the
    phantom.  A collider whose last exact distance ``known[k]``, less all it has moved since
    (``travelled[k]``), still clears that is not measured again.  ``prev`` (n, 6; NaN: unknown,
    then ``fallback`` is the motion) holds the segments of the previous check."""
    collider_segments(states[:, :3], states[:, 3:], offset, axis, half, P, Q)
    lo, hi = np.empty(3, np.int64), np.empty(3, np.int64)
    x, y = np.empty(3), np.empty(3)
    for k in range(P.shape[0]):
        if prev[k, 0] != prev[k, 0]:
            moved = fallback
            travelled[k] = math.inf
        else:
            a = b = 0.0
            for i in range(3):
                a += (P[k, i] - prev[k, i]) ** 2
                b += (Q[k, i] - prev[k, 3 + i]) ** 2
            moved = math.sqrt(max(a, b))
            travelled[k] += moved
        for i in range(3):
            prev[k, i] = P[k, i]
            prev[k, 3 + i] = Q[k, i]
        limit = reach + 2.0 * moved + MOTION_FLOOR
        if known[k] - travelled[k] >= limit:
            on[k] = False  # a point of the segment moves no more than its farther end
            continue
        d = _clearance(
            P[k], Q[k], R[k], limit + KNOWN_SLACK, V, F, planes, origin, cell, dims, start,
            items, spheres, stamp, lo, hi, x, y,
        )  # fmt: skip
        known[k] = d
        travelled[k] = 0.0
        on[k] = d < limit


def triangle_grid(
    V: np.ndarray, F: np.ndarray, cell: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A uniform grid over the mesh's box: ``(origin, dims, start, items)`` where cell ``i``
    lists the triangles ``items[start[i]:start[i+1]]`` whose boxes overlap it."""
    lo, hi = V.min(axis=0) - cell, V.max(axis=0) + cell
    dims = np.maximum(1, np.ceil((hi - lo) / cell).astype(np.int64))
    tri = V[F]  # (n, 3, 3)
    a = np.floor((tri.min(axis=1) - lo) / cell).astype(np.int64)
    b = np.floor((tri.max(axis=1) - lo) / cell).astype(np.int64)
    cells: list[np.ndarray] = []
    owners: list[np.ndarray] = []
    for t in range(len(F)):
        ix, iy, iz = (np.arange(a[t, i], b[t, i] + 1) for i in range(3))
        g = np.stack(np.meshgrid(ix, iy, iz, indexing="ij"), -1).reshape(-1, 3)
        cells.append((g[:, 0] * dims[1] + g[:, 1]) * dims[2] + g[:, 2])
        owners.append(np.full(len(g), t, np.int64))
    flat, own = np.concatenate(cells), np.concatenate(owners)
    order = np.argsort(flat, kind="stable")
    flat, own = flat[order], own[order]
    start = np.searchsorted(flat, np.arange(int(np.prod(dims)) + 1)).astype(np.int64)
    return lo, dims, start, own


class ProximityFilter:
    """Which colliders are near enough to the phantom to need its contacts.

    Args:
        vertices, faces: The phantom's collision mesh in the world frame [m].
        spheres: Obstacle spheres, rows ``(x, y, z, radius)`` in the world [m].
        half_length, radius, offset, axis: Per collider, a capsule: the segment of
            ``2·half_length`` [m] along the unit ``axis`` through ``offset`` (both in its link's
            centre-of-mass frame), and its ``radius`` [m] (a sphere: ``half_length`` 0).
        reach: Distance [m] below which a collider collides (plus its motion allowance).
        margin: The mesh's collision margin [m] (its surface is that far out).
    """

    def __init__(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        spheres: np.ndarray,
        half_length: np.ndarray,
        radius: np.ndarray,
        offset: np.ndarray,
        axis: np.ndarray,
        reach: float = DEFAULT_REACH,
        margin: float = 0.0,
        cell: float = 0.01,
    ) -> None:
        self.V = np.ascontiguousarray(vertices, dtype=float)
        self.F = np.ascontiguousarray(faces, dtype=np.int64)
        self.spheres = np.ascontiguousarray(spheres, dtype=float).reshape(-1, 4)
        self.half = np.asarray(half_length, dtype=float)
        self.radius = np.asarray(radius, dtype=float) + margin
        self.offset = np.asarray(offset, dtype=float).reshape(-1, 3)
        self.axis = np.asarray(axis, dtype=float).reshape(-1, 3)
        self.reach = float(reach)
        self.cell = float(cell)
        self.origin, self.dims, self.start, self.items = triangle_grid(self.V, self.F, cell)
        self.planes = np.empty((len(self.F), 10))
        triangle_planes(self.V, self.F, self.planes)
        self.stamp = np.zeros(len(self.F) + 1, np.int64)
        n = len(self.half)
        self._P, self._Q = np.empty((n, 3)), np.empty((n, 3))
        self._prev = np.full((n, 6), np.nan)
        self.known = np.zeros(n)
        self.travelled = np.full(n, np.inf)
        self.on = np.ones(n, dtype=bool)

    def invalidate(self) -> None:
        """Forget the colliders' motion (after a teleport): the next check allows for any."""
        self._prev[:] = np.nan

    def segments(self, pos: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The colliders' segments in the world from their links' centre-of-mass frames
        (``pos`` (n, 3), unit quaternions ``quat`` (n, 4) x, y, z, w)."""
        collider_segments(pos, quat, self.offset, self.axis, self.half, self._P, self._Q)
        return self._P, self._Q

    def update(self, states: np.ndarray, fallback: float = 0.01) -> np.ndarray:
        """Check the colliders from their links' centre-of-mass states (n, 7: position and
        quaternion x, y, z, w); returns which must collide (bool, n).  ``fallback`` [m] is the
        motion allowed for when the previous positions are unknown."""
        proximity_check(
            np.ascontiguousarray(states, dtype=float).reshape(-1, 7),
            self.offset,
            self.axis,
            self.half,
            self.radius,
            self.reach,
            fallback,
            self._P,
            self._Q,
            self._prev,
            self.known,
            self.travelled,
            self.V,
            self.F,
            self.planes,
            self.origin,
            self.cell,
            self.dims,
            self.start,
            self.items,
            self.spheres,
            self.stamp,
            self.on,
        )
        return self.on

    def distances(self, states: np.ndarray, cap: float = 0.05) -> np.ndarray:
        """Each collider's distance to the phantom [m] (``cap`` when farther), measured now."""
        st = np.asarray(states, dtype=float).reshape(-1, 7)
        P, Q = self.segments(st[:, :3], st[:, 3:])
        out = np.empty(len(P))
        clearances(
            P, Q, self.radius, np.full(len(P), cap), self.V, self.F, self.planes, self.origin,
            self.cell, self.dims, self.start, self.items, self.spheres, self.stamp, out,
        )  # fmt: skip
        return out
