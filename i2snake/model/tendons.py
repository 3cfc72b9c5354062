"""Tendon routing, closed-form tendon lengths and the capstan map motor ↔ section angles.

Geometry of one rolling joint (``research/algorithms.md`` §2.1): the two vertebrae roll on
cylinders of radius r; a tendon at lateral offset d (measured along the side that closes for
a positive turn) leaves each contact face through a hole at depth e below the rolling apex.
The configuration is mirror-symmetric about the contact plane, so the straight chord between
the two holes is, for a joint angle θ,

    L(θ) = 2 [ r − (r − e)·cos(θ/2) − d·sin(θ/2) ],      L(0) = 2e.

A tendon's length is the sum of these chords over the joints it crosses plus the constant
lengths inside the rigid vertebrae (where it may move across the body, as the coupling
tendons do).

Routing (26 tendons; ``Tendons`` in the platform configuration):

* **Actuation** (4 per section): an antagonistic pair per plane, anchored on the section's
  last vertebra, crossing every joint from the base; on the outer circle at 270° (A+), 90° (A−),
  0° (B+), 180° (B−), all turned by the section's ``section_angle_offsets`` so that the 12
  tendons passing the proximal vertebrae do not share holes.  Because of that offset a
  tendon also has a lever arm on the other plane's joints, and a distal tendon crosses the
  proximal joints: the motor map couples sections and planes.  Both are in the closed form.
* **Coupling** (4 per section, passive): for each plane, two crossed tendons anchored on the
  vertebra before the plane's first joint and on the one after its second joint.  They sit at
  +d at the first joint and −d at the second, and on the neutral line of the orthogonal joint
  between, so their length is constant exactly when the two same-plane joints turn equally:
  they are the mechanical coupling of the paper.
* **Roll** (2): on the base pulley, paying out ±R_pulley·q_roll.

Capstans: motor m drives one actuation pair antagonistically (pulls one tendon by R·φ while
releasing the other by R·φ).  Its angle for a snake configuration q is

    φ_m(q) = (ΔL₋(q) − ΔL₊(q)) / (2 R_capstan),

and the pair's *length mismatch* ``ΔL₊ + ΔL₋`` is what the capstan cannot give: positive =
the path needs more cable (over-tension, tendon stretch), negative = slack.  With the holes on
the rolling-centre line (e = r) the mismatch is zero everywhere (§2.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from i2snake.config.platform import SECTION_NAMES, Snake
from i2snake.errors import I2SnakeError, InvalidInput
from i2snake.model.snake import ACTUATED, actuated_index, closing_direction

_PLANE_ANGLE = {
    ("A", +1): 1.5 * math.pi,
    ("A", -1): 0.5 * math.pi,
    ("B", +1): 0.0,
    ("B", -1): math.pi,
}


@dataclass(frozen=True)
class Tendon:
    """One tendon's route.

    Attributes:
        name: e.g. ``proximal_A+`` (actuation), ``middle_B_couple1`` (coupling), ``roll+``.
        kind: ``actuation``, ``coupling`` or ``roll``.
        joints: Rolling joints crossed (1-based), base to tip.
        lateral: Hole position (x, y) [m] at each crossed joint, in the vertebra frames.
        motor: Index in q of the motor's DOF (actuation and roll), else -1.
        sign: +1 for the tendon the motor pulls for a positive angle, −1 for its antagonist.
    """

    name: str
    kind: str
    joints: tuple[int, ...]
    lateral: tuple[tuple[float, float], ...]
    motor: int = -1
    sign: int = 0


def route_tendons(cfg: Snake) -> list[Tendon]:
    """The 26 tendon routes of the configured snake."""
    t = cfg.tendons
    out: list[Tendon] = []
    for s, sec in enumerate(SECTION_NAMES):
        last = 4 * (s + 1)
        off = t.section_angle_offsets[s]
        for p, plane in enumerate(("A", "B")):
            for sign in (+1, -1):
                a = _PLANE_ANGLE[(plane, sign)] + off
                xy = (t.actuation_radius * math.cos(a), t.actuation_radius * math.sin(a))
                out.append(
                    Tendon(
                        f"{sec}_{plane}{'+' if sign > 0 else '-'}",
                        "actuation",
                        tuple(range(1, last + 1)),
                        (xy,) * last,
                        motor=1 + 2 * s + p,
                        sign=sign,
                    )
                )
        rc = t.coupling_radius
        for p, plane in enumerate(("A", "B")):
            first = 4 * s + 1 + p  # A: joints 1,2,3 of the section; B: joints 2,3,4
            joints = (first, first + 1, first + 2)
            for i, sign in enumerate((+1, -1), start=1):
                # +d at the first joint, on the orthogonal joint's neutral line, −d at the last
                b = closing_direction(first)
                plus = (sign * rc * b[0], sign * rc * b[1])
                minus = (-plus[0], -plus[1])
                lat = (plus, plus, minus)
                out.append(Tendon(f"{sec}_{plane}_couple{i}", "coupling", joints, lat))
    for sign in (+1, -1):
        out.append(Tendon(f"roll{'+' if sign > 0 else '-'}", "roll", (), (), motor=0, sign=sign))
    return out


class TendonModel:
    """Closed-form tendon lengths and the capstan map for a snake configuration.

    Args:
        cfg: The snake configuration.
    """

    def __init__(self, cfg: Snake) -> None:
        self.cfg = cfg
        self.tendons = route_tendons(cfg)
        self.names = [t.name for t in self.tendons]
        n = cfg.rolling_joints
        # lever arms d[t, j] of tendon t at joint j (0 where it does not cross)
        self.lever = np.zeros((len(self.tendons), n))
        self.crosses = np.zeros((len(self.tendons), n), dtype=bool)
        for i, tendon in enumerate(self.tendons):
            for k, xy in zip(tendon.joints, tendon.lateral, strict=True):
                self.lever[i, k - 1] = float(np.dot(xy, closing_direction(k)))
                self.crosses[i, k - 1] = True
        self._pairs = []
        for m in range(1, 7):
            plus = next(i for i, t in enumerate(self.tendons) if t.motor == m and t.sign > 0)
            minus = next(i for i, t in enumerate(self.tendons) if t.motor == m and t.sign < 0)
            self._pairs.append((plus, minus))
        # joint k is driven by q[actuated_index(k)]; rolling-joint angle θ = q/2
        self._joint_q = np.array([actuated_index(k) for k in range(1, n + 1)])
        self._scatter = np.zeros((n, 7))  # joint k → its coordinate: ∂θ-rows summed per q
        self._scatter[np.arange(n), self._joint_q] = 1.0
        self._plus = np.array([p for p, _ in self._pairs])
        self._minus = np.array([m for _, m in self._pairs])

    @property
    def count(self) -> int:
        """Number of tendons (26 for the paper's snake)."""
        return len(self.tendons)

    # -- lengths ---------------------------------------------------------------------------
    def _theta(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise InvalidInput(f"expected 7 finite snake coordinates {ACTUATED}, got {q!r}")
        return 0.5 * q[self._joint_q]

    def chord(self, theta: np.ndarray, lever: np.ndarray) -> np.ndarray:
        """L(θ) of the module docstring [m] (element-wise)."""
        r, e = self.cfg.rolling_radius, self.cfg.tendons.hole_depth
        return 2.0 * (r - (r - e) * np.cos(theta / 2) - lever * np.sin(theta / 2))

    def length_changes(self, q: np.ndarray) -> np.ndarray:
        """ΔL of every tendon from the straight snake [m] (roll tendons: on the pulley)."""
        theta = self._theta(q)
        dl = np.where(
            self.crosses, self.chord(theta[None, :], self.lever) - self.chord(0.0, self.lever), 0.0
        )
        out = dl.sum(axis=1)
        for i, t in enumerate(self.tendons):
            if t.kind == "roll":
                out[i] = -t.sign * self.cfg.tendons.roll_pulley_radius * float(np.asarray(q)[0])
        return out

    def joint_chords(self, q: np.ndarray) -> np.ndarray:
        """Chord length of every tendon at every joint it crosses [m] (0 elsewhere), (26, 12)."""
        theta = self._theta(q)
        return np.where(self.crosses, self.chord(theta[None, :], self.lever), 0.0)

    # -- capstans --------------------------------------------------------------------------
    def motor_angles(self, q: np.ndarray) -> np.ndarray:
        """Capstan angles φ [rad] of the 7 motors that hold the snake at ``q``."""
        dl = self.length_changes(q)
        R = self.cfg.tendons.capstan_radius
        phi = np.empty(7)
        phi[0] = float(np.asarray(q)[0]) * self.cfg.tendons.roll_pulley_radius / R
        for m, (plus, minus) in enumerate(self._pairs, start=1):
            phi[m] = (dl[minus] - dl[plus]) / (2.0 * R)
        return phi

    def motor_jacobian(self, q: np.ndarray) -> np.ndarray:
        """∂φ/∂q (7×7), closed form."""
        theta = self._theta(q)
        r, e = self.cfg.rolling_radius, self.cfg.tendons.hole_depth
        R = self.cfg.tendons.capstan_radius
        # dL/dθ = (r−e) sin(θ/2) − d cos(θ/2);  dθ/dq = 1/2
        dchord = np.where(
            self.crosses, ((r - e) * np.sin(theta / 2) - self.lever * np.cos(theta / 2)) * 0.5, 0.0
        )
        J = np.zeros((7, 7))
        J[0, 0] = self.cfg.tendons.roll_pulley_radius / R
        J[1:] = ((dchord[self._minus] - dchord[self._plus]) / (2.0 * R)) @ self._scatter
        return J

    def section_angles(
        self, phi: np.ndarray, q0: np.ndarray | None = None, tol: float = 1e-13
    ) -> np.ndarray:
        """Inverse of :meth:`motor_angles`: the q that the motor angles ``phi`` hold (Newton).

        Raises:
            I2SnakeError: if Newton does not converge (motor angles far outside the workspace).
        """
        phi = np.asarray(phi, dtype=float)
        if phi.shape != (7,) or not np.all(np.isfinite(phi)):
            raise InvalidInput(f"expected 7 finite motor angles, got {phi!r}")
        q = np.zeros(7) if q0 is None else np.array(q0, dtype=float)
        for _ in range(50):
            err = self.motor_angles(q) - phi
            if np.max(np.abs(err)) < tol:
                return q
            q = q - np.linalg.solve(self.motor_jacobian(q), err)
        raise I2SnakeError(f"motor angles {phi.tolist()} do not map to a snake configuration")

    def pair_mismatch(self, q: np.ndarray) -> np.ndarray:
        """ΔL₊ + ΔL₋ of the 6 actuation pairs [m]: > 0 over-tension, < 0 slack."""
        dl = self.length_changes(q)
        return np.array([dl[p] + dl[m] for p, m in self._pairs])

    def coupling_error(self, q: np.ndarray) -> np.ndarray:
        """Length change of each coupling tendon [m]: 0 when the coupling is respected."""
        dl = self.length_changes(q)
        return np.array([dl[i] for i, t in enumerate(self.tendons) if t.kind == "coupling"])

    def workspace_report(self, samples: int = 2000, seed: int = 0) -> dict:
        """Slack and over-tension of each antagonistic pair over random configurations."""
        rng = np.random.default_rng(seed)
        lo = np.array([self.cfg.roll_limits[0]] + [self.cfg.section_limits[0]] * 6)
        hi = np.array([self.cfg.roll_limits[1]] + [self.cfg.section_limits[1]] * 6)
        mis = np.array([self.pair_mismatch(rng.uniform(lo, hi)) for _ in range(samples)])
        phi = np.array([self.motor_angles(q) for q in (lo, hi)])
        return {
            "samples": samples,
            "hole_depth_m": self.cfg.tendons.hole_depth,
            "rolling_radius_m": self.cfg.rolling_radius,
            "pairs": [
                {
                    "motor": ACTUATED[m],
                    "max_over_tension_m": float(max(mis[:, m - 1].max(), 0.0)),
                    "max_slack_m": float(max(-mis[:, m - 1].min(), 0.0)),
                }
                for m in range(1, 7)
            ],
            "motor_range_rad": [[float(a), float(b)] for a, b in zip(phi[0], phi[1], strict=True)],
        }
