"""Small dense linear algebra for the control loops, compiled with numba (``cache=True``).

Everything here works on preallocated float64 arrays and never allocates in the hot path more
than a few small temporaries; the public wrappers live in :mod:`i2snake.control.dls`,
:mod:`i2snake.control.nullspace` and :mod:`i2snake.control.admittance`.  No ``np.linalg``
(numba's needs SciPy's LAPACK): the symmetric eigen-decomposition is a cyclic Jacobi sweep,
which is exact to rounding for the 2×2 … 8×8 matrices ``J Jᵀ`` met here.

Conventions: a Jacobian ``J`` is m×n (task × joints); a task error / velocity ``e`` is m;
``w`` is a column weight (``J_w = J·diag(w)``, the joint-limit modification; ones for plain
DLS); ``active`` (0/1) removes saturated joints from the solution.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# params vector layout of the DLS kernels
P_MU0 = 0  # manipulability √det(J Jᵀ) below which damping starts
P_LAMBDA_MAX = 1  # damping at μ = 0 [task units]
P_SIGMA_TOL = 2  # singular values below this are treated as 0 in the exact pseudo-inverse
P_GAIN = 3  # fraction of the pose error corrected per iteration (pose kernels)
P_ERROR = 4  # 0: Δx = [Δp; log3] (decoupled), 1: the constant-twist Δx from log6
N_PARAMS = 5


@njit(cache=True)
def sym_eig(A, W, V):  # pragma: no cover - compiled
    """Eigen-decomposition of the symmetric m×m ``A`` (overwritten): ``A = V diag(W) Vᵀ``."""
    m = A.shape[0]
    for i in range(m):
        for j in range(m):
            V[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(30):
        off = 0.0
        diag = 0.0
        for i in range(m):
            diag += A[i, i] * A[i, i]
            for j in range(i + 1, m):
                off += A[i, j] * A[i, j]
        if off <= 1e-32 * diag or off == 0.0:
            break
        for p in range(m - 1):
            for r in range(p + 1, m):
                apr = A[p, r]
                if apr == 0.0:
                    continue
                theta = (A[r, r] - A[p, p]) / (2.0 * apr)
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(m):
                    akp = A[k, p]
                    akr = A[k, r]
                    A[k, p] = c * akp - s * akr
                    A[k, r] = s * akp + c * akr
                for k in range(m):
                    apk = A[p, k]
                    ark = A[r, k]
                    A[p, k] = c * apk - s * ark
                    A[r, k] = s * apk + c * ark
                for k in range(m):
                    vkp = V[k, p]
                    vkr = V[k, r]
                    V[k, p] = c * vkp - s * vkr
                    V[k, r] = s * vkp + c * vkr
    for i in range(m):
        W[i] = A[i, i]


@njit(cache=True)
def cholesky(A, L):  # pragma: no cover - compiled
    """``A = L Lᵀ`` (lower L); returns the smallest pivot ``L_ii²`` (≤ 0: not positive definite)."""
    m = A.shape[0]
    piv = np.inf
    for j in range(m):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if s < piv:
            piv = s
        if s <= 0.0:
            return s
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, m):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    return piv


@njit(cache=True)
def chol_solve(L, b, x):  # pragma: no cover - compiled
    """Solve ``L Lᵀ x = b``."""
    m = L.shape[0]
    for i in range(m):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, m):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True)
def damped_solve(J, e, dq0, w, active, params, dq):  # pragma: no cover - compiled
    """``dq = w ∘ (J_w^λ e + (I − J_w⁺ J_w) dq0)`` over the active joints; returns the
    manipulability ``μ = √det(J_w J_wᵀ)``.

    ``J_w^λ = J_wᵀ (J_w J_wᵀ + λ² I)⁻¹`` is the singularity-robust inverse of Nakamura &
    Hanafusa with their damping ``λ² = λ_max² (1 − μ/μ₀)²`` for ``μ < μ₀`` and 0 above; the
    projector uses the exact Moore–Penrose inverse (Cholesky of ``J_w J_wᵀ``; at a singularity,
    where that fails, a Jacobi eigen-decomposition truncated at ``σ < sigma_tol``), so the
    null-space term never moves the task to first order.
    """
    m, n = J.shape
    Jw = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            Jw[i, j] = J[i, j] * w[j] * active[j]
    A = np.empty((m, m))
    for i in range(m):
        for k in range(i, m):
            s = 0.0
            for j in range(n):
                s += Jw[i, j] * Jw[k, j]
            A[i, k] = s
            A[k, i] = s
    Jd = np.empty(m)
    for i in range(m):
        s = 0.0
        for j in range(n):
            s += Jw[i, j] * dq0[j] * active[j]
        Jd[i] = s
    tol2 = params[P_SIGMA_TOL] ** 2
    L = np.empty((m, m))
    piv = cholesky(A, L)
    coef = np.zeros(m)  # joint vector = J_wᵀ coef
    if piv > tol2:
        mu = 1.0
        for i in range(m):
            mu *= L[i, i]
        lam2 = 0.0
        if mu < params[P_MU0]:
            r = 1.0 - mu / params[P_MU0]
            lam2 = params[P_LAMBDA_MAX] ** 2 * r * r
        z = np.empty(m)
        chol_solve(L, Jd, z)
        y = np.empty(m)
        if lam2 > 0.0:
            for i in range(m):
                A[i, i] += lam2
            cholesky(A, L)
        chol_solve(L, e, y)
        for i in range(m):
            coef[i] = y[i] - z[i]
    else:
        W = np.empty(m)
        V = np.empty((m, m))
        sym_eig(A, W, V)
        mu = 1.0
        for i in range(m):
            mu *= math.sqrt(max(W[i], 0.0))
        lam2 = params[P_LAMBDA_MAX] ** 2
        if mu < params[P_MU0]:
            r = 1.0 - mu / params[P_MU0]
            lam2 *= r * r
        else:
            lam2 = 0.0
        for k in range(m):
            u = 0.0
            c = 0.0
            for i in range(m):
                u += V[i, k] * e[i]
                c += V[i, k] * Jd[i]
            g = 0.0
            if W[k] + lam2 > tol2:
                g = u / (W[k] + lam2)
            h = 0.0
            if W[k] > tol2:
                h = c / W[k]
            for i in range(m):
                coef[i] += V[i, k] * (g - h)
    for j in range(n):
        s = 0.0
        for i in range(m):
            s += Jw[i, j] * coef[i]
        dq[j] = w[j] * active[j] * (s + dq0[j])
    return mu


@njit(cache=True)
def projector(J, tol, N):  # pragma: no cover - compiled
    """``N = I − J⁺ J`` with the exact (truncated at σ < tol) pseudo-inverse."""
    m, n = J.shape
    A = np.empty((m, m))
    for i in range(m):
        for k in range(i, m):
            s = 0.0
            for j in range(n):
                s += J[i, j] * J[k, j]
            A[i, k] = s
            A[k, i] = s
    W = np.empty(m)
    V = np.empty((m, m))
    sym_eig(A, W, V)
    # J⁺J = Jᵀ V diag(1/W) Vᵀ J = Σ_k (Jᵀ v_k)(Jᵀ v_k)ᵀ / W_k
    for a in range(n):
        for b in range(n):
            N[a, b] = 1.0 if a == b else 0.0
    g = np.empty(n)
    for k in range(m):
        if W[k] <= tol * tol:
            continue
        for j in range(n):
            s = 0.0
            for i in range(m):
                s += J[i, j] * V[i, k]
            g[j] = s
        for a in range(n):
            for b in range(n):
                N[a, b] -= g[a] * g[b] / W[k]


@njit(cache=True)
def limited_step(J, e, q, dq0, w, lower, upper, dq_max, params, q_out):  # pragma: no cover
    """One limited IK increment: ``q_out = q + dq``; returns the manipulability of the final solve.

    1. ``dq`` from :func:`damped_solve` over all joints.
    2. Every joint that would leave ``[lower, upper]`` is stopped exactly at its limit, its
       column removed and its contribution ``J_i dq_i`` taken out of the task; solve again
       (at most n passes).  A joint already at a limit and pushed outwards gets ``dq_i = 0``.
    3. The whole ``dq`` is scaled uniformly so that ``|dq_i| ≤ dq_max_i`` (direction kept,
       so the null-space term stays in the null space).
    """
    m, n = J.shape
    active = np.ones(n)
    fixed = np.zeros(n)
    rhs = e.copy()
    dq = np.empty(n)
    sigma = 0.0
    for _pass in range(n + 1):
        sigma = damped_solve(J, rhs, dq0, w, active, params, dq)
        worst = -1
        for j in range(n):
            if active[j] == 0.0:
                continue
            qj = q[j] + dq[j]
            if qj > upper[j] or qj < lower[j]:
                worst = j
                lim = upper[j] if qj > upper[j] else lower[j]
                d = lim - q[j]
                # a joint outside its limit (start) is not pushed further out
                if (qj > upper[j] and d < 0.0) or (qj < lower[j] and d > 0.0):
                    d = 0.0
                fixed[j] = d
                active[j] = 0.0
                for i in range(m):
                    rhs[i] -= J[i, j] * d
        if worst < 0:
            break
    scale = 1.0
    for j in range(n):
        dj = dq[j] + fixed[j] * (1.0 - active[j])
        dq[j] = dj
        a = abs(dj)
        if a * scale > dq_max[j]:
            scale = dq_max[j] / a
    for j in range(n):
        q_out[j] = q[j] + scale * dq[j]
    return sigma


@njit(cache=True)
def log3(R, out):  # pragma: no cover - compiled
    """Rotation vector of ``R`` (robust near 0 and π)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    c = 0.5 * (tr - 1.0)
    if c > 1.0:
        c = 1.0
    if c < -1.0:
        c = -1.0
    th = math.acos(c)
    vx = R[2, 1] - R[1, 2]
    vy = R[0, 2] - R[2, 0]
    vz = R[1, 0] - R[0, 1]
    if th < 1e-6:
        k = 0.5 + th * th / 12.0
        out[0], out[1], out[2] = k * vx, k * vy, k * vz
    elif th < math.pi - 1e-4:
        k = th / (2.0 * math.sin(th))
        out[0], out[1], out[2] = k * vx, k * vy, k * vz
    else:
        # near π: axis from the symmetric part, sign from the skew part
        d0 = max(R[0, 0] - c, 0.0)
        d1 = max(R[1, 1] - c, 0.0)
        d2 = max(R[2, 2] - c, 0.0)
        ax = math.sqrt(d0 / (1.0 - c))
        ay = math.sqrt(d1 / (1.0 - c))
        az = math.sqrt(d2 / (1.0 - c))
        if ax >= ay and ax >= az:
            ay = math.copysign(ay, R[0, 1] + R[1, 0])
            az = math.copysign(az, R[0, 2] + R[2, 0])
            if vx < 0.0:
                ax, ay, az = -ax, -ay, -az
        elif ay >= az:
            ax = math.copysign(ax, R[0, 1] + R[1, 0])
            az = math.copysign(az, R[1, 2] + R[2, 1])
            if vy < 0.0:
                ax, ay, az = -ax, -ay, -az
        else:
            ax = math.copysign(ax, R[0, 2] + R[2, 0])
            ay = math.copysign(ay, R[1, 2] + R[2, 1])
            if vz < 0.0:
                ax, ay, az = -ax, -ay, -az
        nrm = math.sqrt(ax * ax + ay * ay + az * az)
        out[0], out[1], out[2] = th * ax / nrm, th * ay / nrm, th * az / nrm


@njit(cache=True)
def pose_error(T_cur, T_des, out):  # pragma: no cover - compiled
    """Δx(T_des, T_cur) = [p_des − p_cur; log3(R_des R_curᵀ)] (world-aligned, 6)."""
    R = np.empty((3, 3))
    for i in range(3):
        out[i] = T_des[i, 3] - T_cur[i, 3]
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += T_des[i, k] * T_cur[j, k]
            R[i, j] = s
    r = np.empty(3)
    log3(R, r)
    out[3], out[4], out[5] = r[0], r[1], r[2]


@njit(cache=True)
def twist_error(T_cur, T_des, out):  # pragma: no cover - compiled
    """The constant-twist Δx: the world-aligned velocity ``[R v_b; R ω_b]`` of the frame moving
    from ``T_cur`` to ``T_des`` in unit time with the constant body twist
    ``(v_b, ω_b) = log6(T_cur⁻¹ T_des)``."""
    Rr = np.empty((3, 3))  # R_curᵀ R_des
    pr = np.empty(3)  # R_curᵀ (p_des − p_cur)
    for i in range(3):
        s = 0.0
        for k in range(3):
            s += T_cur[k, i] * (T_des[k, 3] - T_cur[k, 3])
        pr[i] = s
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += T_cur[k, i] * T_des[k, j]
            Rr[i, j] = s
    w = np.empty(3)
    log3(Rr, w)
    th2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    th = math.sqrt(th2)
    # c2 = (1 − (θ/2)·cot(θ/2)) / θ²: its series below 1e-2 (the next term, θ⁶/1209600, is
    # below 1e-18 there), the half-angle form above (1 − cos θ loses 2e-16/θ² relative)
    if th < 1e-2:
        c2 = 1.0 / 12.0 + th2 / 720.0 + th2 * th2 / 30240.0
    else:
        h = 0.5 * th
        c2 = (1.0 - h / math.tan(h)) / th2
    # v_b = V⁻¹ pr,  V⁻¹ = I − ½[w]× + c2 [w]×²
    wxp = np.empty(3)
    wxp[0] = w[1] * pr[2] - w[2] * pr[1]
    wxp[1] = w[2] * pr[0] - w[0] * pr[2]
    wxp[2] = w[0] * pr[1] - w[1] * pr[0]
    wxwxp = np.empty(3)
    wxwxp[0] = w[1] * wxp[2] - w[2] * wxp[1]
    wxwxp[1] = w[2] * wxp[0] - w[0] * wxp[2]
    wxwxp[2] = w[0] * wxp[1] - w[1] * wxp[0]
    vb = np.empty(3)
    for i in range(3):
        vb[i] = pr[i] - 0.5 * wxp[i] + c2 * wxwxp[i]
    for i in range(3):
        a = 0.0
        b = 0.0
        for k in range(3):
            a += T_cur[i, k] * vb[k]
            b += T_cur[i, k] * w[k]
        out[i] = a
        out[3 + i] = b


@njit(cache=True)
def task_error(T_cur, T_des, params, out):  # pragma: no cover - compiled
    """Δx of the kind ``params[P_ERROR]`` selects, times ``params[P_GAIN]``."""
    if params[P_ERROR] == 1.0:
        twist_error(T_cur, T_des, out)
    else:
        pose_error(T_cur, T_des, out)
    g = params[P_GAIN]
    for i in range(6):
        out[i] *= g


@njit(cache=True)
def jlm_weights(q, dq_star, lower, upper, power, h_min, mask, h):  # pragma: no cover
    """Joint-limit Jacobian modification gains (see :mod:`i2snake.control.jlm`)."""
    for j in range(q.shape[0]):
        h[j] = 1.0
        if mask[j] == 0.0:
            continue
        mid = 0.5 * (upper[j] + lower[j])
        half = 0.5 * (upper[j] - lower[j])
        if not half > 0.0:  # no range (or NaN limits): nothing to modify
            continue
        x = (q[j] - mid) / half
        if x * dq_star[j] > 0.0:  # moving towards the nearer limit
            x = min(abs(x), 1.0)
            h[j] = max(1.0 - x**power, h_min)


@njit(cache=True)
def exp3(r, R):  # pragma: no cover - compiled
    """Rodrigues: ``R = Exp(r)``."""
    th = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    if th < 1e-8:
        a = 1.0 - th * th / 6.0
        b = 0.5 - th * th / 24.0
    else:
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / (th * th)
    x, y, z = r[0], r[1], r[2]
    R[0, 0] = 1.0 - b * (y * y + z * z)
    R[1, 1] = 1.0 - b * (x * x + z * z)
    R[2, 2] = 1.0 - b * (x * x + y * y)
    R[0, 1] = -a * z + b * x * y
    R[1, 0] = a * z + b * x * y
    R[0, 2] = a * y + b * x * z
    R[2, 0] = -a * y + b * x * z
    R[1, 2] = -a * x + b * y * z
    R[2, 1] = a * x + b * y * z


# admittance state layout (per 3-D channel: translation, rotation)
#   v[3], F_eff_prev[3]
@njit(cache=True)
def coulomb_tustin(F, v, F_prev, a, b, fc, eps_v, F_eff_out):  # pragma: no cover
    """One Tustin step of ``m v̇ + f v = F − F_C`` (Eq. 10–12, vector form) in place.

    ``v`` (in/out) is the velocity; ``F_prev`` (in/out) the previous effective force.  The
    Coulomb case is chosen from the previous velocity.  While sliding with ``|F| ≤ f_c`` the
    body sticks at zero when its new velocity would reverse (the literal law chatters,
    research §5) or is within ``2·b·f_c`` of zero, the most one sample of friction changes the
    speed: with ``F`` at an angle to ``v`` and ``|F|`` within 0.3 % of ``f_c`` the velocity
    otherwise turns without ever reversing, a two-sample cycle at ``|v| ≈ b·f_c`` (5 µm/s with
    the paper's parameters) that creeps on for ever.  ``|F| = 0`` at rest sticks (also for
    ``f_c = 0``).  Returns the case: 0 stick, 1 break-away, 2 sliding, 3 sliding → stuck.
    """
    nF = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
    nv = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    case = 2
    if nv < eps_v:
        if nF < fc or nF == 0.0:
            case = 0
            for i in range(3):
                F_eff_out[i] = 0.0
        else:
            case = 1
            for i in range(3):
                F_eff_out[i] = F[i] - fc * F[i] / nF
    else:
        for i in range(3):
            F_eff_out[i] = F[i] - fc * v[i] / nv
    if case == 0:
        for i in range(3):
            v[i] = 0.0
            F_prev[i] = 0.0
        return case
    vn = np.empty(3)
    dot = 0.0
    nvn2 = 0.0
    for i in range(3):
        vn[i] = a * v[i] + b * (F_eff_out[i] + F_prev[i])
        dot += vn[i] * v[i]
        nvn2 += vn[i] * vn[i]
    band = 2.0 * b * fc
    if case == 2 and nF <= fc and (dot < 0.0 or nvn2 <= band * band):
        for i in range(3):
            v[i] = 0.0
            F_prev[i] = 0.0
            F_eff_out[i] = 0.0
        return 3
    for i in range(3):
        v[i] = vn[i]
        F_prev[i] = F_eff_out[i]
    return case


@njit(cache=True)
def admittance_step(wrench, state, coef, T):  # pragma: no cover - compiled
    """One 6-DOF admittance step.

    ``state`` = [p(3), R(9, row-major), v(3), ω(3), F_prev(3), τ_prev(3)];
    ``coef`` = [a_t, b_t, f_c, ε_v, a_r, b_r, τ_c, ε_ω, dt].  Returns ``case_t + 4·case_r``
    (see :func:`coulomb_tustin`), or −1 with the state untouched if the wrench is not finite.
    The position is advanced by the
    trapezoid (Tustin of 1/s): ``p += dt/2 (v_k + v_{k−1})``; the orientation by
    ``R ← Exp(dt/2 (ω_k + ω_{k−1})) R`` (ω in the world frame).
    """
    for i in range(6):
        if not math.isfinite(wrench[i]):
            return -1
    dt = coef[8]
    v = state[12:15]
    om = state[15:18]
    v_old = v.copy()
    om_old = om.copy()
    Fe = np.empty(3)
    c1 = coulomb_tustin(wrench[0:3], v, state[18:21], coef[0], coef[1], coef[2], coef[3], Fe)
    c2 = coulomb_tustin(wrench[3:6], om, state[21:24], coef[4], coef[5], coef[6], coef[7], Fe)
    for i in range(3):
        state[i] += 0.5 * dt * (v[i] + v_old[i])
    r = np.empty(3)
    for i in range(3):
        r[i] = 0.5 * dt * (om[i] + om_old[i])
    if r[0] != 0.0 or r[1] != 0.0 or r[2] != 0.0:
        dR = np.empty((3, 3))
        exp3(r, dR)
        Rn = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                s = 0.0
                for k in range(3):
                    s += dR[i, k] * state[3 + 3 * k + j]
                Rn[i, j] = s
        for i in range(3):
            for j in range(3):
                state[3 + 3 * i + j] = Rn[i, j]
    return c1 + 4 * c2


@njit(cache=True)
def admittance_steps(wrench, state, coef, n):  # pragma: no cover - compiled
    """``n`` steps of :func:`admittance_step` with the same wrench; the last step's cases
    (−1, the state untouched, if the wrench is not finite)."""
    c = 0
    for _ in range(n):
        c = admittance_step(wrench, state, coef, coef[8])
        if c < 0:
            return c
    return c


#: a sample counts as taken at a step's time up to this much after it [s] (the sample and step
#: grids meet exactly in theory; in floating point k/8000 and t − j·50e-6 differ by ~1e-19)
ZOH_TOLERANCE = 1e-9


@njit(cache=True)
def zoh_indices(t_samples, t_end, dt, idx):  # pragma: no cover - compiled
    """Zero-order hold of a sampled input over ``n = len(idx)`` steps of ``dt`` ending at
    ``t_end``: ``idx[j]`` is the newest sample at or before the step time
    ``t_end − (n − 1 − j)·dt`` (increasing times ``t_samples``; sample 0 is held before its
    own time)."""
    n = idx.shape[0]
    m = t_samples.shape[0]
    i = 0
    for j in range(n):
        tau = t_end - (n - 1 - j) * dt + ZOH_TOLERANCE
        while i + 1 < m and t_samples[i + 1] <= tau:
            i += 1
        idx[j] = i


@njit(cache=True)
def admittance_steps_sampled(t_samples, wrenches, t_end, n, state, coef):  # pragma: no cover
    """``n`` steps of :func:`admittance_step` ending at ``t_end``, step ``j`` with the sample
    :func:`zoh_indices` picks.  The last step's cases; −2 if the sample times are not finite
    and increasing, −1 if a sample a step would use is not finite (the state untouched)."""
    m = t_samples.shape[0]
    if not math.isfinite(t_end):
        return -2
    for i in range(m):
        if not math.isfinite(t_samples[i]) or (i > 0 and t_samples[i] <= t_samples[i - 1]):
            return -2
    idx = np.empty(n, dtype=np.int64)
    zoh_indices(t_samples, t_end, coef[8], idx)
    for j in range(n):
        for i in range(6):
            if not math.isfinite(wrenches[idx[j], i]):
                return -1
    c = 0
    for j in range(n):
        c = admittance_step(wrenches[idx[j]], state, coef, coef[8])
    return c


@njit(cache=True)
def eq16_increment(T_fm, F, k, dt, joint, dq0):  # pragma: no cover - compiled
    """Eq. 16 over one period: ``dq0 = k·(T_fm·F)·dt`` for a 7×3 map; for a 1×3 map the
    ``joint`` only, the others 0.  False (``dq0`` unset) if the force is not finite."""
    for j in range(3):
        if not math.isfinite(F[j]):
            return False
    if T_fm.shape[0] == 1:
        for i in range(dq0.shape[0]):
            dq0[i] = 0.0
        s = 0.0
        for j in range(3):
            s += T_fm[0, j] * F[j]
        dq0[joint] = k * s * dt
    else:
        for i in range(T_fm.shape[0]):
            s = 0.0
            for j in range(3):
                s += T_fm[i, j] * F[j]
            dq0[i] = k * s * dt
    return True


# cfg rows of the fixed-size pose kernels
CFG_LOWER, CFG_UPPER, CFG_DQ_MAX, CFG_WEIGHT = 0, 1, 2, 3


@njit(cache=True)
def arm_pose_step(J, T_cur, T_des, q, dq0, cfg, params, q_out):  # pragma: no cover
    """:func:`limited_step` towards ``T_des`` with ``e = gain · Δx(T_des, T_cur)``.

    ``cfg`` rows: lower, upper, dq_max, weight.  Returns the manipulability, or NaN (and
    ``q_out = q``: a safe hold) if any input is not finite.
    """
    n = q.shape[0]
    bad = False
    for j in range(n):
        if not (math.isfinite(q[j]) and math.isfinite(dq0[j])):
            bad = True
    for i in range(4):
        for k in range(4):
            if not math.isfinite(T_des[i, k]):
                bad = True
    if bad:
        for j in range(n):
            q_out[j] = q[j]
        return np.nan
    e = np.empty(6)
    task_error(T_cur, T_des, params, e)
    return limited_step(
        J,
        e,
        q,
        dq0,
        cfg[CFG_WEIGHT],
        cfg[CFG_LOWER],
        cfg[CFG_UPPER],
        cfg[CFG_DQ_MAX],
        params,
        q_out,
    )


@njit(cache=True)
def jlm_pose_step(J, T_cur, T_des, q, cfg, mask, jlm, params, q_out):  # pragma: no cover
    """Pose step with the joint-limit Jacobian modification (see :mod:`..jlm`).

    Pass 1: the limited DLS increment ``dq*`` with the column weights ``w = cfg[CFG_WEIGHT]``
    (its direction decides which joints move towards a limit).  Pass 2: the same with the
    weights ``w ∘ h(q, dq*)``, ``h`` on the joints where ``mask`` is 1.  ``jlm`` = [power,
    h_min, enabled (0/1)].  Returns the manipulability of the modified Jacobian, or NaN (and
    ``q_out = q``) on non-finite input.
    """
    n = q.shape[0]
    bad = False
    for j in range(n):
        if not math.isfinite(q[j]):
            bad = True
    for i in range(4):
        for k in range(4):
            if not math.isfinite(T_des[i, k]):
                bad = True
    if bad:
        for j in range(n):
            q_out[j] = q[j]
        return np.nan
    e = np.empty(6)
    task_error(T_cur, T_des, params, e)
    dq0 = np.zeros(n)
    lower, upper, dq_max, w = cfg[CFG_LOWER], cfg[CFG_UPPER], cfg[CFG_DQ_MAX], cfg[CFG_WEIGHT]
    mu = limited_step(J, e, q, dq0, w, lower, upper, dq_max, params, q_out)
    if jlm[2] == 0.0:
        return mu
    dq_star = np.empty(n)
    for j in range(n):
        dq_star[j] = q_out[j] - q[j]
    h = np.empty(n)
    jlm_weights(q, dq_star, lower, upper, jlm[0], jlm[1], mask, h)
    for j in range(n):
        h[j] *= w[j]
    return limited_step(J, e, q, dq0, h, lower, upper, dq_max, params, q_out)


@njit(cache=True)
def virtual_base_pose(T_root_virb, qb, out):  # pragma: no cover - compiled
    """``out = T_vir,b · Rx(α) Ry(β) Rz(γ) · Tz(d)`` for ``qb = (α, β, γ, d)``."""
    ca, sa = math.cos(qb[0]), math.sin(qb[0])
    cb, sb = math.cos(qb[1]), math.sin(qb[1])
    cc, sc = math.cos(qb[2]), math.sin(qb[2])
    R = np.empty((3, 3))
    R[0, 0] = cb * cc
    R[0, 1] = -cb * sc
    R[0, 2] = sb
    R[1, 0] = ca * sc + sa * sb * cc
    R[1, 1] = ca * cc - sa * sb * sc
    R[1, 2] = -sa * cb
    R[2, 0] = sa * sc - ca * sb * cc
    R[2, 1] = sa * cc + ca * sb * sc
    R[2, 2] = ca * cb
    d = qb[3]
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += T_root_virb[i, k] * R[k, j]
            out[i, j] = s
        s = T_root_virb[i, 3]
        for k in range(3):
            s += T_root_virb[i, k] * R[k, 2] * d
        out[i, 3] = s
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@njit(cache=True)
def dual_step_prepare(
    T_base_world, T_world_des, q_base, q_snake, C, T_des, qv, q_full
):  # pragma: no cover
    """The dual-step IK's inputs: ``T_des = T_base_world·T_world_des`` (4×4), ``qv =
    [q_base; q_snake]`` (11) and the virtual chain's pinocchio configuration ``C·qv``."""
    for i in range(4):
        for j in range(4):
            s = 0.0
            for k in range(4):
                s += T_base_world[i, k] * T_world_des[k, j]
            T_des[i, j] = s
    nb = q_base.shape[0]
    for i in range(nb):
        qv[i] = q_base[i]
    for i in range(q_snake.shape[0]):
        qv[nb + i] = q_snake[i]
    for r in range(C.shape[0]):
        s = 0.0
        for c in range(C.shape[1]):
            s += C[r, c] * qv[c]
        q_full[r] = s


@njit(cache=True)
def dual_step_snake(
    J, Csel, cols, T_cur, T_des, qv, cfg, mask, jlm, params, T_root_virb, T_vir_p
):  # pragma: no cover
    """Step (i) of the dual-step IK on the virtual chain: the JLM pose step of the enabled
    coordinates ``cols`` of ``qv`` (in place), with ``J·Csel`` their Jacobian, then Eq. 6's
    ``T_vir,p`` from the new virtual base joints ``qv[:4]``.  Returns the manipulability, or
    NaN (``qv`` and ``T_vir_p`` untouched) on non-finite input."""
    n = cols.shape[0]
    Js = np.empty((6, n))
    for i in range(6):
        for j in range(n):
            s = 0.0
            for k in range(J.shape[1]):
                s += J[i, k] * Csel[k, j]
            Js[i, j] = s
    x = np.empty(n)
    for j in range(n):
        x[j] = qv[cols[j]]
    out = np.empty(n)
    mu = jlm_pose_step(Js, T_cur, T_des, x, cfg, mask, jlm, params, out)
    if mu != mu:
        return mu
    for j in range(n):
        qv[cols[j]] = out[j]
    virtual_base_pose(T_root_virb, qv[:4], T_vir_p)
    return mu


@njit(cache=True)
def max_abs_diff(a, b):  # pragma: no cover - compiled
    """``max |a − b|`` of two vectors of the same length (NaN if any difference is NaN)."""
    m = 0.0
    for i in range(a.shape[0]):
        d = abs(a[i] - b[i])
        if d > m or d != d:
            m = d
    return m


@njit(cache=True)
def line_distance(T, p):  # pragma: no cover - compiled
    """Distance from the point ``p`` (3) to the line through ``T``'s origin along its z axis."""
    r0, r1, r2 = p[0] - T[0, 3], p[1] - T[1, 3], p[2] - T[2, 3]
    d = T[0, 2] * r0 + T[1, 2] * r1 + T[2, 2] * r2
    e0, e1, e2 = r0 - T[0, 2] * d, r1 - T[1, 2] * d, r2 - T[2, 2] * d
    return math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
