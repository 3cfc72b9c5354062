"""Hands-on admittance control (Eqs. 10–12) for translation and rotation.

Translation: ``m ẍ + f ẋ = F_eff`` (Eq. 10), i.e. ``X/F_eff = 1/(m s² + f s)`` (Eq. 11),
discretised with the bilinear (Tustin) transform at ``dt`` (50 µs in the paper).  Splitting
Eq. 11 into ``V/F_eff = 1/(m s + f)`` and ``X/V = 1/s`` and applying
``s → (2/dt)(z − 1)/(z + 1)`` to both gives, exactly::

    v_k = a v_{k−1} + b (F_eff,k + F_eff,k−1),   a = (2m − f dt)/(2m + f dt),  b = dt/(2m + f dt)
    x_k = x_{k−1} + dt/2 (v_k + v_{k−1})

(|a| < 1 for all m, f, dt > 0; DC gain 1/f exactly, so the steady speed is (|F| − f_c)/f.)

Coulomb friction, Eq. 12 (vector form, ``F_eff = F_ext − F_C``), the case chosen from the
previous velocity:

* ``|v| < ε_v`` and ``|F| < f_c``: ``F_C = F``  → no motion (stick);
* ``|v| < ε_v`` and ``|F| ≥ f_c``: ``F_C = f_c F/|F|`` (break-away);
* otherwise ``F_C = f_c v/|v|`` (sliding).

Stick rule: with ``ε_v = 1e-9`` the literal law chatters after a release — friction overshoots
zero within one sample and ``|v|`` never falls below ε_v (research notes §5).  So while sliding
with ``|F| ≤ f_c``, a velocity that would reverse (``v_k · v_{k−1} < 0``) or that is within
``2·b·f_c`` of zero (the most one sample of friction changes the speed; 10 µm/s with the
paper's parameters) is set to zero, with ``F_eff = 0`` stored for the next step: the motion
stops exactly and stays stopped.  The band matters when ``F`` is at an angle to ``v`` and
``|F|`` within 0.3 % of ``f_c``: the velocity then turns without reversing, in a two-sample
cycle at ``|v| ≈ b·f_c``, and would creep on for ever.  At rest, ``|F| = 0`` sticks for any
``f_c`` (``f_c = 0`` included).

Rotation is the same law with inertia ``I``, rotational damping ``f_r`` and Coulomb torque
``τ_c`` on the angular velocity ω (world frame); the orientation is advanced through the
exponential map, ``R_k = Exp(dt/2 (ω_k + ω_{k−1})) R_{k−1}`` (the trapezoid on SO(3)).
The paper gives no rotational values; the defaults below are chosen to give the same 62.5 ms
time constant as the translation and 1.25 rad/s per N·m.

The wrench is sampled (the paper reads the sensor at 8 kHz, 2.5 steps per sample):
:meth:`Admittance.step_samples` holds each sample from its own time until the next one's
(zero-order hold), so a force that changes inside a 1 ms tick acts from when it was measured.
The first sample is held before its own time: the caller passes the previous tick's newest
there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from i2snake.config.schema import check_bounds, param
from i2snake.control import _kernels as K
from i2snake.errors import InvalidInput


@dataclass(frozen=True, kw_only=True)
class AdmittanceParams:
    """Admittance parameters (defaults: the paper's translational values, Fig. 8a)."""

    mass: float = param(0.5, gt=0.0, unit="kg", doc="m [paper]")
    damping: float = param(8.0, gt=0.0, unit="kg/s", doc="f [paper]")
    coulomb: float = param(0.1, ge=0.0, unit="N", doc="f_c [paper]")
    eps_v: float = param(1e-9, gt=0.0, unit="m/s", doc="ε_v [paper]")
    inertia: float = param(0.05, gt=0.0, unit="kg·m²", doc="I [chosen]")
    rot_damping: float = param(0.8, gt=0.0, unit="N·m·s/rad", doc="f_r [chosen]")
    coulomb_torque: float = param(0.01, ge=0.0, unit="N·m", doc="τ_c [chosen]")
    eps_w: float = param(1e-9, gt=0.0, unit="rad/s", doc="ε_ω [chosen]")
    dt: float = param(50e-6, gt=0.0, unit="s", doc="discretisation step [paper: 50 µs]")

    def __post_init__(self) -> None:
        check_bounds(self)

    def tustin(self) -> tuple[float, float, float, float]:
        """``(a_t, b_t, a_r, b_r)`` of the discrete velocity recursions."""
        m, f, i, fr, T = self.mass, self.damping, self.inertia, self.rot_damping, self.dt
        return (
            (2 * m - f * T) / (2 * m + f * T),
            T / (2 * m + f * T),
            (2 * i - fr * T) / (2 * i + fr * T),
            T / (2 * i + fr * T),
        )

    def coefficients(self) -> np.ndarray:
        """The kernel's coefficient vector."""
        a_t, b_t, a_r, b_r = self.tustin()
        return np.array(
            [a_t, b_t, self.coulomb, self.eps_v, a_r, b_r, self.coulomb_torque, self.eps_w, self.dt]
        )


def zoh_indices(t_samples: np.ndarray, t_end: float, dt: float, n: int) -> np.ndarray:
    """For each of ``n`` steps of ``dt`` [s] ending at ``t_end`` [s], the index of the newest of
    the increasing ``t_samples`` [s] at or before it (0 before the first: sample 0 is held)."""
    idx = np.empty(int(n), dtype=np.int64)
    K.zoh_indices(np.asarray(t_samples, dtype=float), float(t_end), float(dt), idx)
    return idx


class Admittance:
    """6-DOF admittance: wrench in, pose and twist out, one :meth:`step` per ``dt``.

    Args:
        params: Parameters.
        T_start: Initial pose (4×4) of the controlled frame, in the frame the wrench is
            expressed in (world axes; the caller rotates the sensor wrench there).
    """

    def __init__(
        self, params: AdmittanceParams | None = None, T_start: np.ndarray | None = None
    ) -> None:
        self.params = params or AdmittanceParams()
        self._coef = self.params.coefficients()
        self._state = np.zeros(24)
        self.reset(np.eye(4) if T_start is None else T_start)

    def reset(self, T_start: np.ndarray) -> None:
        """Start at rest at ``T_start`` (friction state cleared)."""
        T = np.asarray(T_start, dtype=float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InvalidInput(f"expected a finite 4×4 pose, got shape {T.shape}")
        self._state[:] = 0.0
        self._state[0:3] = T[:3, 3]
        self._state[3:12] = T[:3, :3].reshape(9)

    def place(
        self,
        T: np.ndarray,
        velocity: np.ndarray | None = None,
        angular_velocity: np.ndarray | None = None,
    ) -> None:
        """Move the state to pose ``T`` with the given velocities [m/s, rad/s, world axes]
        (default: zero), keeping the input history of the recursion: what the controlled frame
        really did when it could not follow (a caller's anti-windup).  With zero velocities
        this is :meth:`reset` without clearing the friction state: a resting admittance stays
        at rest (stick) where it is placed."""
        T = np.asarray(T, dtype=float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InvalidInput(f"expected a finite 4×4 pose, got shape {T.shape}")
        v = np.zeros(3) if velocity is None else np.asarray(velocity, dtype=float)
        w = np.zeros(3) if angular_velocity is None else np.asarray(angular_velocity, dtype=float)
        if (
            v.shape != (3,)
            or w.shape != (3,)
            or not (np.isfinite(v).all() and np.isfinite(w).all())
        ):
            raise InvalidInput("admittance: expected finite 3-vectors for the velocities")
        self._state[0:3] = T[:3, 3]
        self._state[3:12] = T[:3, :3].reshape(9)
        self._state[12:15] = v
        self._state[15:18] = w

    @property
    def at_rest(self) -> bool:
        """Both velocities exactly zero (at the start, or stopped by the stick rule)."""
        return not self._state[12:18].any()

    def step(self, wrench: np.ndarray, n: int = 1) -> int:
        """Advance ``n`` steps of ``dt`` with the wrench ``(Fx, Fy, Fz, τx, τy, τz)`` [N, N·m]
        (held over the ``n`` steps: the runtime's 20 per 1 ms tick run in one compiled loop).

        Returns the friction cases ``case_t + 4·case_r`` of the last step (0 stick,
        1 break-away, 2 sliding, 3 stopped by the stick rule).  A non-finite wrench raises
        :class:`InvalidInput` and leaves the state unchanged (the pose holds).
        """
        if type(wrench) is not np.ndarray or wrench.shape != (6,) or wrench.dtype != np.float64:
            wrench = np.asarray(wrench, dtype=float)
            if wrench.shape != (6,):
                raise InvalidInput(f"admittance: expected a wrench of 6 values, got {wrench.shape}")
        if n == 1:
            c = K.admittance_step(wrench, self._state, self._coef, self._coef[8])
        else:
            c = K.admittance_steps(wrench, self._state, self._coef, int(n))
        if c < 0:
            raise InvalidInput(f"admittance: non-finite wrench {np.asarray(wrench).tolist()}")
        return c

    def step_samples(
        self, t_samples: np.ndarray, wrenches: np.ndarray, t_end: float, n: int
    ) -> int:
        """Advance ``n`` steps of ``dt`` ending at ``t_end`` [s] with a sampled wrench: the step
        at ``t_end − (n − 1 − j)·dt`` takes the newest sample at or before it (zero-order hold).

        Args:
            t_samples: Sample times [s], increasing, on the clock of ``t_end`` (m,).
            wrenches: The samples ``(Fx, Fy, Fz, τx, τy, τz)`` [N, N·m] (m, 6).  Sample 0 is
                also held before its own time (pass the previous tick's newest there).
            t_end: Time of the last step [s].
            n: Steps.

        Returns the friction cases of the last step (as :meth:`step`).  A non-finite sample
        that a step would use raises :class:`InvalidInput` and leaves the state unchanged.
        """
        if not (isinstance(n, int | np.integer) and n >= 1):
            raise InvalidInput(f"admittance: expected a number of steps >= 1, got {n!r}")
        t, w = t_samples, wrenches
        if not (
            type(t) is np.ndarray
            and t.dtype == np.float64
            and type(w) is np.ndarray
            and w.dtype == np.float64
        ):
            t = np.asarray(t, dtype=float)
            w = np.asarray(w, dtype=float)
        m = t.shape[0] if t.ndim == 1 else 0
        if m < 1 or w.shape != (m, 6):
            raise InvalidInput(
                f"admittance: expected m >= 1 sample times and m×6 wrenches, got {t.shape} "
                f"and {w.shape}"
            )
        c = K.admittance_steps_sampled(t, w, float(t_end), int(n), self._state, self._coef)
        if c == -2:
            raise InvalidInput(f"admittance: sample times must be finite and increasing: {t}")
        if c < 0:
            raise InvalidInput(f"admittance: non-finite wrench among {w.tolist()}")
        return c

    @property
    def pose(self) -> np.ndarray:
        """Current pose (4×4)."""
        T = np.eye(4)
        T[:3, 3] = self._state[0:3]
        T[:3, :3] = self._state[3:12].reshape(3, 3)
        return T

    @property
    def position(self) -> np.ndarray:
        """Current position [m] (3, a copy)."""
        return self._state[0:3].copy()

    @property
    def velocity(self) -> np.ndarray:
        """Current linear velocity [m/s] (3, a copy)."""
        return self._state[12:15].copy()

    @property
    def angular_velocity(self) -> np.ndarray:
        """Current angular velocity, world axes [rad/s] (3, a copy)."""
        return self._state[15:18].copy()
