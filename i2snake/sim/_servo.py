"""The joint servo of the simulated snake and instruments, compiled with numba.

One call per physics step evaluates the stable-PD law of :meth:`World._servo` on the block of
snake and instrument joints, with the consistent re-solve of saturated joints.  It replaces
about twenty small numpy operations (≈ 100 µs of interpreter overhead per step) by one
compiled call; the arithmetic is the same.  The Cholesky kernels are the control loops' own.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from i2snake.control._kernels import chol_solve, cholesky


@njit(cache=True)
def servo_factor(M, implicit, A, L):  # pragma: no cover - compiled
    """``L Lᵀ = M + diag(implicit)``: the servo's implicit inertia, refreshed every few steps."""
    n = M.shape[0]
    for i in range(n):
        for j in range(n):
            A[i, j] = M[i, j]
        A[i, i] += implicit[i]
    return cholesky(A, L)


@njit(cache=True)
def stable_pd(
    M, L, h, f, q, v, q_target, v_target, kp, kd, implicit, tau_max, dt, A, L_sat, tau, a
):  # pragma: no cover - compiled
    """Stable-PD torques of one block of joints, saturated consistently (see ``World._servo``).

    ``M`` is the block's inertia, ``L`` the Cholesky factor of ``M + diag(implicit)``; ``h``
    the block's bias forces; ``f`` the known coupling force of the rest of the body on the
    block (``M_ba·a_a`` for a prescribed acceleration ``a_a`` of the joints outside it);
    ``v_target`` the set-point's velocity (its feed-forward).  ``A`` and ``L_sat`` are n×n work arrays; ``tau`` receives the
    torques and ``a`` the accelerations they will cause.  Returns the number of saturated
    joints.
    """
    n = h.shape[0]
    p = np.empty(n)
    rhs = np.empty(n)
    hf = np.empty(n)
    for i in range(n):
        # the coupling moves to the right-hand side: (M + implicit)·a = p − f, τ = h + p − implicit·a
        p[i] = -kp[i] * (q[i] + v[i] * dt - q_target[i]) - kd[i] * (v[i] - v_target[i]) - f[i]
        hf[i] = h[i] + f[i]
    h = hf
    chol_solve(L, p, a)
    sat = np.zeros(n, dtype=np.bool_)
    nsat = 0
    for i in range(n):
        tau[i] = h[i] + p[i] - implicit[i] * a[i]
        if abs(tau[i]) > tau_max[i]:
            sat[i] = True
            nsat += 1
    for _ in range(4):
        if nsat == 0:
            break
        # saturated joints apply their limit; the others are re-solved knowing that, so the
        # prediction stays consistent (a naive clip destabilises the chain)
        for i in range(n):
            for j in range(n):
                A[i, j] = M[i, j]
            if sat[i]:
                t = min(max(tau[i], -tau_max[i]), tau_max[i])
                rhs[i] = t - h[i]
                tau[i] = t
            else:
                A[i, i] += implicit[i]
                rhs[i] = p[i]
        cholesky(A, L_sat)
        chol_solve(L_sat, rhs, a)
        grown = 0
        for i in range(n):
            if not sat[i]:
                tau[i] = h[i] + p[i] - implicit[i] * a[i]
                if abs(tau[i]) > tau_max[i]:
                    grown += 1
        if grown == 0:
            break
        for i in range(n):
            if abs(tau[i]) > tau_max[i]:
                sat[i] = True
        nsat += grown
    for i in range(n):
        tau[i] = min(max(tau[i], -tau_max[i]), tau_max[i])
    return nsat


class ServoBlock:
    """One block of joints under stable PD: indices into the full joint vector, gains, limits
    and the work arrays of :func:`stable_pd` (allocated once)."""

    def __init__(
        self,
        idx: np.ndarray,
        kp: np.ndarray,
        kd: np.ndarray,
        tau_max: np.ndarray,
        dt: float,
    ) -> None:
        n = len(idx)
        self.idx = np.asarray(idx)
        self.ix = np.ix_(self.idx, self.idx)
        self.kp = np.ascontiguousarray(kp, dtype=float)
        self.kd = np.ascontiguousarray(kd, dtype=float)
        self.tau_max = np.ascontiguousarray(tau_max, dtype=float)
        self.implicit = self.kd * dt + self.kp * dt**2
        self.dt = float(dt)
        self.M = np.zeros((n, n))
        self.L = np.zeros((n, n))
        self.L_sat = np.zeros((n, n))
        self.work = np.zeros((n, n))
        self.tau = np.zeros(n)
        self.acc = np.zeros(n)

    def factor(self, M_full: np.ndarray) -> None:
        """Take this block's inertia from the full (symmetric) joint-space inertia."""
        self.M[:] = M_full[self.ix]
        servo_factor(self.M, self.implicit, self.work, self.L)

    def torques(
        self,
        h: np.ndarray,
        f: np.ndarray,
        q: np.ndarray,
        v: np.ndarray,
        q_target: np.ndarray,
        v_target: np.ndarray,
    ) -> np.ndarray:
        """The block's torques (full-vector arguments except ``f``, the block's coupling force;
        the result is the block's, reused; ``self.acc`` holds the accelerations)."""
        i = self.idx
        stable_pd(
            self.M,
            self.L,
            h[i],
            f,
            q[i],
            v[i],
            q_target[i],
            v_target[i],
            self.kp,
            self.kd,
            self.implicit,
            self.tau_max,
            self.dt,
            self.work,
            self.L_sat,
            self.tau,
            self.acc,
        )
        return self.tau
