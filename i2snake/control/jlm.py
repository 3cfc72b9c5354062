"""Joint-limit-based Jacobian modification for the snake (the paper's ref. 2, reconstructed).

The paper maps the master's motion to the snake tip with a "joint limit based Jacobian
modification" (Berthet-Rayne et al., RA-L 2018), which we could not read.  This module
implements the reconstruction of ``research/algorithms.md`` §1.4, exactly as follows.

For joint ``i`` with limits ``[l_i, u_i]`` let ``x_i = (2 q_i − u_i − l_i)/(u_i − l_i) ∈ [−1, 1]``
(0 mid-range, ±1 on a limit).  Given the unmodified increment ``dq*`` (plain DLS):

    h_i = max(1 − |x_i|^p, h_min)   if x_i · dq*_i > 0 (joint i moves towards its nearer limit)
    h_i = 1                         otherwise (moving away from it, or not a modified joint)

    J_m = J · diag(h),      dq = diag(h) · J_m^λ · e

(``J_m^λ`` the damped inverse of :mod:`.dls`; position and velocity limits applied after, as
for plain DLS).  So:

* a joint far from its limits is almost unaffected (``p = 4``: ``h = 0.94`` halfway to a
  limit); one approaching a limit is progressively taken out of the solution and the others
  take over, continuously (no hard clamping, no jump in ``dq``); a joint moving away from a
  limit is never slowed;
* the task is still met exactly while ``J_m`` keeps full row rank, because
  ``J dq = J_m J_m⁺ e = e``: the modification only redistributes the redundancy;
* only the snake's 7 coordinates are modified (the virtual base and the arm are not).

In the dual-step IK this is step 1's solver; ``i2snake bench ik`` compares it with plain DLS
(method ``dual_step_plain_dls``), reporting the smallest joint-limit margin of each and the
samples on which a coordinate was clamped on a limit.  On the built-in ``near_limit`` screw
(``scenes/bench_ik.yaml``: the distal section's path comes 0.9° from its 80° limit) plain DLS
runs a coordinate into its limit, where the limited step clamps it, and its max tip error is
2.3–2.4× the JLM's; the JLM shares the bend out over the other sections and keeps ~2° from
every limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from i2snake.config.schema import check_bounds, param
from i2snake.control import _kernels as K


@dataclass(frozen=True, kw_only=True)
class JlmParams:
    """Parameters of the joint-limit Jacobian modification."""

    enabled: bool = True
    power: float = param(4.0, gt=0.0, doc="p of h = 1 − |x|^p")
    h_min: float = param(1e-3, ge=0.0, lt=1.0, doc="smallest column gain")

    def __post_init__(self) -> None:
        check_bounds(self)

    def vector(self) -> np.ndarray:
        """The kernel's parameter vector ``[power, h_min, enabled]``."""
        return np.array([self.power, self.h_min, 1.0 if self.enabled else 0.0])


def jlm_gains(
    q: np.ndarray,
    dq_star: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    params: JlmParams | None = None,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """The column gains ``h`` (see the module docstring) for joints where ``mask`` is true."""
    p = params or JlmParams()
    q = np.ascontiguousarray(q, dtype=float)
    n = q.shape[0]
    m = np.ones(n) if mask is None else np.asarray(mask, dtype=float)
    h = np.empty(n)
    K.jlm_weights(
        q,
        np.ascontiguousarray(dq_star, dtype=float),
        np.ascontiguousarray(lower, dtype=float),
        np.ascontiguousarray(upper, dtype=float),
        p.power,
        p.h_min,
        np.ascontiguousarray(m),
        h,
    )
    return h


def limit_margin(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Smallest distance of any joint to one of its limits [rad or m]."""
    q = np.asarray(q, dtype=float)
    return float(np.min(np.minimum(q - np.asarray(lower), np.asarray(upper) - q)))
