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
def any_beyond(v, idx, tol):  # pragma: no cover - compiled
    """Whether any ``|v[idx]|`` exceeds ``tol`` (one compiled call: numpy's is 2 µs)."""
    for i in idx:
        if abs(v[i]) > tol:
            return True
    return False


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
    M, L, h, f, q, v, q_target, v_target, kp, kd, c, implicit, tau_max, dt, A, L_sat, tau, a
):  # pragma: no cover - compiled
    """Stable-PD torques of one block of joints, saturated consistently (see ``World._servo``).

    ``M`` is the block's inertia, ``L`` the Cholesky factor of ``M + diag(implicit)`` with
    ``implicit = (kd + c)·dt + kp·dt²``; ``h`` the bias forces the block's servo compensates
    (``h_own`` of :func:`platform_servo`); ``f`` the known force of the rest of the body on the
    block beyond them (``M_ba·a_a + h − h_own`` for a prescribed acceleration ``a_a`` of the
    joints outside it), which acts and is predicted; ``v_target`` the set-point's velocity (its
    feed-forward); ``c`` the joints' own viscous damping (friction of the joint and its
    tendons), implicit like the gains: ``−c·(v + a·dt)``, never clipped, so a joint whose
    motor is saturated is still damped.  Only the motor's part is saturated at ``tau_max``.
    ``A`` and ``L_sat`` are n×n work arrays; ``tau`` receives the torques (motor + damping,
    what the joint gets) and ``a`` the accelerations they will cause.  Returns the number of
    saturated joints.
    """
    n = h.shape[0]
    p = np.empty(n)
    rhs = np.empty(n)
    hf = np.empty(n)
    tm = np.empty(n)  # the motors' torques
    for i in range(n):
        # the coupling moves to the right-hand side: (M + implicit)·a = p − f, τ = h + p − implicit·a
        p[i] = (
            -kp[i] * (q[i] + v[i] * dt - q_target[i])
            - kd[i] * (v[i] - v_target[i])
            - c[i] * v[i]
            - f[i]
        )
        hf[i] = h[i] + f[i]
    h = hf
    chol_solve(L, p, a)
    sat = np.zeros(n, dtype=np.bool_)
    nsat = 0
    for i in range(n):
        tm[i] = h[i] + p[i] - implicit[i] * a[i] + c[i] * (v[i] + a[i] * dt)
        if abs(tm[i]) > tau_max[i]:
            sat[i] = True
            nsat += 1
    for _ in range(4):
        if nsat == 0:
            break
        # saturated joints apply their limit (and their damping); the others are re-solved
        # knowing that, so the prediction stays consistent (a naive clip destabilises the chain)
        for i in range(n):
            for j in range(n):
                A[i, j] = M[i, j]
            if sat[i]:
                t = min(max(tm[i], -tau_max[i]), tau_max[i])
                tm[i] = t
                A[i, i] += c[i] * dt
                rhs[i] = t - h[i] - c[i] * v[i]
            else:
                A[i, i] += implicit[i]
                rhs[i] = p[i]
        cholesky(A, L_sat)
        chol_solve(L_sat, rhs, a)
        grown = 0
        for i in range(n):
            if not sat[i]:
                tm[i] = h[i] + p[i] - implicit[i] * a[i] + c[i] * (v[i] + a[i] * dt)
                if abs(tm[i]) > tau_max[i]:
                    grown += 1
        if grown == 0:
            break
        for i in range(n):
            if abs(tm[i]) > tau_max[i]:
                sat[i] = True
        nsat += grown
    for i in range(n):
        tau[i] = min(max(tm[i], -tau_max[i]), tau_max[i]) - c[i] * (v[i] + a[i] * dt)
    return nsat


@njit(cache=True)
def arm_set_point(q, q_prev, dt, v, q_target, arm_idx):  # pragma: no cover - compiled
    """A new iiwa set-point ``q``: its rate since the previous one ``q_prev`` (``dt`` earlier;
    none when ``dt`` ≤ 0) into ``v``, then ``q`` into ``q_prev`` and into the servo targets
    ``q_target[arm_idx]``.  Returns whether the set-point moves."""
    moving = False
    for i in range(q.shape[0]):
        v[i] = (q[i] - q_prev[i]) / dt if dt > 0.0 else 0.0
        if v[i] != 0.0:
            moving = True
        q_prev[i] = q[i]
        q_target[arm_idx[i]] = q[i]
    return moving


class ServoBlock:
    """One block of joints under stable PD: indices into the full joint vector, gains, the
    joints' own damping, limits and the work arrays of :func:`stable_pd` (allocated once;
    ``acc`` holds the accelerations of the last step)."""

    def __init__(
        self,
        idx: np.ndarray,
        kp: np.ndarray,
        kd: np.ndarray,
        tau_max: np.ndarray,
        dt: float,
        damping: np.ndarray | None = None,
    ) -> None:
        n = len(idx)
        self.idx = np.asarray(idx)
        self.ix = np.ix_(self.idx, self.idx)
        self.kp = np.ascontiguousarray(kp, dtype=float)
        self.kd = np.ascontiguousarray(kd, dtype=float)
        self.tau_max = np.ascontiguousarray(tau_max, dtype=float)
        self.damping = np.zeros(n) if damping is None else np.ascontiguousarray(damping, float)
        self.implicit = (self.kd + self.damping) * dt + self.kp * dt**2
        self.dt = float(dt)
        self.M = np.zeros((n, n))
        self.L = np.zeros((n, n))
        self.L_sat = np.zeros((n, n))
        self.work = np.zeros((n, n))
        self.tau = np.zeros(n)
        self.acc = np.zeros(n)


@njit(cache=True)
def servo_refresh(
    M_full, body, arm, implicit, M_body, A, L, M_body_arm, M_arm_arm
):  # pragma: no cover - compiled
    """From pinocchio's joint-space inertia (upper triangle filled): the body block, its
    factor ``L Lᵀ = M_body + diag(implicit)``, and the arm's blocks.  Returns the factor's
    smallest pivot."""
    nb, na = body.shape[0], arm.shape[0]
    for i in range(nb):
        for j in range(nb):
            r, c = body[i], body[j]
            M_body[i, j] = M_full[r, c] if r <= c else M_full[c, r]
        for j in range(na):
            r, c = body[i], arm[j]
            M_body_arm[i, j] = M_full[r, c] if r <= c else M_full[c, r]
    for i in range(na):
        for j in range(na):
            r, c = arm[i], arm[j]
            M_arm_arm[i, j] = M_full[r, c] if r <= c else M_full[c, r]
    return servo_factor(M_body, implicit, A, L)


@njit(cache=True)
def platform_servo(
    h,
    h_own,
    q,
    v,
    body,
    arm,
    q_target,
    v_target,
    M_body,
    L,
    M_body_arm,
    M_arm_arm,
    kp,
    kd,
    damping,
    implicit,
    tau_max_body,
    q_cmd,
    elapsed,
    v_ref,
    tau_max_arm,
    position_gain,
    dt,
    A,
    L_sat,
    tau_body,
    acc,
    tau,
    stop_lower,
    stop_upper,
):  # pragma: no cover - compiled
    """The whole platform's joint torques for one step (see ``World._servo``).

    The arm (indices ``arm``) gets the acceleration that lands it on its set-point
    trajectory, ``q_cmd + v_ref·elapsed`` (the command sent ``elapsed`` seconds ago, moving
    at ``v_ref``), with ``v_ref`` (closing ``position_gain`` of any gap), within
    ``tau_max_arm``; the body
    (``body``: snake and instruments) gets the stable PD of :func:`stable_pd`, with the
    arm's motion as a known coupling force.  ``h`` holds the bias forces of the whole platform
    as it moves; ``h_own`` those it would have with the arm at rest (the body's gravity and
    its own Coriolis forces), all the body's servo compensates: what the arm's motion does to
    the body on top of that (``M_ba·a_arm`` and the bias forces of the arm's velocity,
    ``h − h_own``) acts on it, as the real base's motion acts on the real snake, and is
    predicted.  ``tau`` (full) receives the torques.
    Returns how many joints are outside ``[stop_lower, stop_upper]`` (the joint stops the
    world has not added yet, see ``World._add_joint_stops``).
    """
    beyond = 0
    for k in range(q.shape[0]):
        if q[k] < stop_lower[k] or q[k] > stop_upper[k]:
            beyond += 1
    nb, na = body.shape[0], arm.shape[0]
    hb, qb, vb, qtb, vtb = np.empty(nb), np.empty(nb), np.empty(nb), np.empty(nb), np.empty(nb)
    for i in range(nb):
        k = body[i]
        hb[i], qb[i], vb[i], qtb[i], vtb[i] = h_own[k], q[k], v[k], q_target[k], v_target[k]
    a_arm = np.empty(na)
    for j in range(na):
        k = arm[j]
        e = q_cmd[j] + v_ref[j] * elapsed - q[k] - v_ref[j] * dt
        a_arm[j] = (v_ref[j] + position_gain * e / dt - v[k]) / dt
    f = np.empty(nb)
    inertial = np.empty(na)
    for _ in range(3):
        for i in range(nb):
            s = h[body[i]] - h_own[body[i]]
            for j in range(na):
                s += M_body_arm[i, j] * a_arm[j]
            f[i] = s
        stable_pd(
            M_body,
            L,
            hb,
            f,
            qb,
            vb,
            qtb,
            vtb,
            kp,
            kd,
            damping,
            implicit,
            tau_max_body,
            dt,
            A,
            L_sat,
            tau_body,
            acc,
        )
        fits = True
        for j in range(na):
            s = 0.0
            for i in range(na):
                s += M_arm_arm[j, i] * a_arm[i]
            for i in range(nb):
                s += M_body_arm[i, j] * acc[i]
            inertial[j] = s
            if abs(h[arm[j]] + s) > tau_max_arm[j]:
                fits = False
        if fits:
            break
        # beyond its torque limits (a set-point stream that starts, stops or jumps): the arm
        # accelerates as hard as its motors allow
        scale = np.inf
        for j in range(na):
            room = max(tau_max_arm[j] - abs(h[arm[j]]), 0.0)
            scale = min(scale, room / max(abs(inertial[j]), 1e-12))
        for j in range(na):
            a_arm[j] *= 0.99 * scale
    for i in range(nb):
        tau[body[i]] = tau_body[i]
    for j in range(na):
        t = h[arm[j]] + inertial[j]
        tau[arm[j]] = min(max(t, -tau_max_arm[j]), tau_max_arm[j])
    return beyond
