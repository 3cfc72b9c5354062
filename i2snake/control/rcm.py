"""The virtual RCM-based chain of the dual-step IK (Fig. 4, Eqs. 1–2) and RCM geometry.

The virtual chain is rooted on the RCM frame: ``T_vir,b = T_rcm · T_vir,init`` (Eq. 2), then a
4-DOF base — a ball joint at the RCM as three revolute joints about x, y, z (in that order)
and a prismatic joint along z — whose output frame ``T_vir,p`` is the snake base; the
post-RCM chain (the snake, 7 coordinates) follows.  So

    T_vir,p(q_b) = T_vir,b · Rx(α) · Ry(β) · Rz(γ) · Tz(d)

and the line through the snake base along its z axis always passes through the RCM, for any
``q_b``.  With ``T_vir,init = I`` the x-y-z ball joint is singular only at β = ±90°, far from
the home pose (snake base along the RCM normal, all angles 0).  Any subset of the four base
joints can be enabled; the others hold the values of the algebraic initialisation (Eq. 1).

The RCM error used everywhere (benchmarks included) is :func:`rcm_distance`: the distance
from the RCM point to the line through the snake base along its z axis.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from i2snake.control import _kernels as K
from i2snake.errors import InvalidInput, NameNotFound
from i2snake.model.snake import SnakeModel

BASE_JOINTS: tuple[str, ...] = ("ball_x", "ball_y", "ball_z", "insertion")
INSERTION_MAX = 0.4  # [m] deepest the virtual prismatic joint takes the snake base past the RCM
"""The 4 virtual base joints, in chain order."""


def rcm_distance(T_snake_base: np.ndarray, p_rcm: np.ndarray) -> float:
    """Distance [m] from ``p_rcm`` to the line through the snake base along its z axis.

    Both in the same frame.  This is the RCM error of a configuration.
    """
    T = np.asarray(T_snake_base, dtype=float)
    p = np.asarray(p_rcm, dtype=float)
    if T.ndim != 2 or T.shape[0] < 3 or T.shape[1] != 4 or p.shape != (3,):
        raise InvalidInput(f"rcm_distance: expected a pose and a point, got {T.shape}, {p.shape}")
    return float(K.line_distance(T, p))  # |r − z(z·r)|, r = p − origin (compiled: every tick)


def shaft_plane_intersection(
    T_snake_base: np.ndarray, p_rcm: np.ndarray, n: np.ndarray
) -> tuple[np.ndarray, float]:
    """Where the shaft line (snake base z axis) meets the incision plane (through ``p_rcm``,
    normal ``n``): ``(p_int, s)`` with ``p_int = p_f + s·d``."""
    p_f, d = T_snake_base[:3, 3], T_snake_base[:3, 2]
    nd = float(n @ d)
    if abs(nd) < 1e-9:
        raise InvalidInput("the shaft is parallel to the incision plane")
    s = float(n @ (np.asarray(p_rcm) - p_f)) / nd
    return p_f + s * d, s


def rcm_plane_task(
    T_snake_base: np.ndarray,
    J_snake_base: np.ndarray,
    p_rcm: np.ndarray,
    U: np.ndarray,
    n: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The 2-D RCM task of Locke & Patel / Azimian et al.: ``(e_rcm, J_rcm)``.

    ``e_rcm = Uᵀ (p_int − p_rcm)`` is the offset, in the incision plane, of the shaft's
    intersection with that plane (2), and ``J_rcm = Uᵀ P_n (J_f − s [d]× J_ω)`` its Jacobian
    (2×n), with ``P_n = I − d nᵀ/(nᵀd)`` the oblique projection onto the plane along the shaft
    and ``J_f``, ``J_ω`` the linear and angular rows of the snake base's world-aligned Jacobian.

    Args:
        T_snake_base: Snake base pose (4×4).
        J_snake_base: Its Jacobian (6×n, world-aligned, same axes).
        p_rcm: RCM point (3).
        U: 3×2 orthonormal basis of the incision plane.
        n: Unit normal of the incision plane (3).
    """
    p_int, s = shaft_plane_intersection(T_snake_base, p_rcm, n)
    d = T_snake_base[:3, 2]
    P_n = np.eye(3) - np.outer(d, n) / float(n @ d)
    # d(d)/dt = ω × d = −[d]× ω
    dx = np.array([[0.0, -d[2], d[1]], [d[2], 0.0, -d[0]], [-d[1], d[0], 0.0]])
    J_int = P_n @ (J_snake_base[:3] - s * dx @ J_snake_base[3:])
    return U.T @ (p_int - np.asarray(p_rcm)), U.T @ J_int


def euler_xyz(R: np.ndarray) -> tuple[float, float, float]:
    """``(α, β, γ)`` with ``R = Rx(α) Ry(β) Rz(γ)``."""
    # atan2, not asin(R02): asin loses half the digits near β = ±90° (1e-9 rad there)
    b = math.atan2(R[0, 2], math.hypot(R[0, 0], R[0, 1]))
    return math.atan2(-R[1, 2], R[2, 2]), b, math.atan2(-R[0, 1], R[0, 0])


class VirtualRcmChain:
    """The virtual RCM-based chain: 4-DOF base at the RCM + the snake (pinocchio model).

    Args:
        snake: The snake model (its pinocchio model is appended after the virtual base).
        T_root_rcm: The RCM frame in the root frame used by the caller (for the dual-step IK:
            the arm base frame), 4×4, z along the insertion.
        T_vir_init: Orientation offset of the ball joint (Eq. 2), identity by default.
        base_lower, base_upper: Limits of the 4 base joints [rad, rad, rad, m]; the insertion
            may reach back a snake length + 5 cm by default.

    Coordinates ``q_vir = (α, β, γ, d, q_snake[7])`` (11); :attr:`C` expands them to the
    pinocchio configuration (29).
    """

    def __init__(
        self,
        snake: SnakeModel,
        T_root_rcm: np.ndarray,
        T_vir_init: np.ndarray | None = None,
        base_lower: tuple[float, ...] | None = None,
        base_upper: tuple[float, ...] = (1.2, 1.2, math.pi, INSERTION_MAX),
    ) -> None:
        if base_lower is None:
            # the snake base may start a whole snake length (and 5 cm) outside the mouth, so
            # that an insertion can begin with the tip at the entry
            base_lower = (-1.2, -1.2, -math.pi, -(snake.cfg.straight_length + 0.05))
        self.snake = snake
        self.T_root_rcm = np.array(T_root_rcm, dtype=float)
        self.T_vir_init = np.eye(4) if T_vir_init is None else np.array(T_vir_init, dtype=float)
        self.T_root_virb = self.T_root_rcm @ self.T_vir_init  # Eq. 2
        base = pin.Model()
        base.name = "virtual_rcm"
        parent = 0
        kinds = (pin.JointModelRX(), pin.JointModelRY(), pin.JointModelRZ(), pin.JointModelPZ())
        for i, (name, kind) in enumerate(zip(BASE_JOINTS, kinds, strict=True)):
            placement = pin.SE3(self.T_root_virb) if i == 0 else pin.SE3.Identity()
            parent = base.addJoint(parent, kind, placement, f"virtual_{name}")
        self._fid_p = base.addFrame(
            pin.Frame("virtual_p", parent, pin.SE3.Identity(), pin.FrameType.OP_FRAME)
        )
        self.model = pin.appendModel(base, snake.model, self._fid_p, pin.SE3.Identity())
        self.data = self.model.createData()
        self.fid_p = self.model.getFrameId("virtual_p")
        self.fid_tip = self.model.getFrameId(snake.prefix + "tip")
        self.C = np.zeros((self.model.nq, 11))
        self.C[:4, :4] = np.eye(4)
        self.C[4:, 4:] = snake.C
        self.lower = np.concatenate([base_lower, snake.lower])
        self.upper = np.concatenate([base_upper, snake.upper])

    @staticmethod
    def columns(enabled: tuple[str, ...]) -> np.ndarray:
        """Indices in ``q_vir`` of the enabled base joints followed by the 7 snake coordinates."""
        for name in enabled:
            if name not in BASE_JOINTS:
                raise NameNotFound("virtual base joint", name, BASE_JOINTS)
        return np.array([i for i, n in enumerate(BASE_JOINTS) if n in enabled] + list(range(4, 11)))

    def initial_base(self, T_root_snake_base: np.ndarray) -> np.ndarray:
        """Eq. 1, algebraically: the base joints ``(α, β, γ, d)`` that put ``T_vir,p`` on the
        given snake base pose (its orientation exactly; its position projected on the line
        through the RCM, if it is off it)."""
        T = np.linalg.solve(self.T_root_virb, T_root_snake_base)
        a, b, c = euler_xyz(T[:3, :3])
        d = float(T[:3, 3] @ T[:3, 2])
        return np.array([a, b, c, d])

    def base_pose(self, q_base: np.ndarray) -> np.ndarray:
        """``T_vir,p`` (the snake base) in the root frame for the 4 base joints (Eq. 6)."""
        qb = np.asarray(q_base, dtype=float)
        if qb.shape != (4,):
            raise InvalidInput(f"expected the 4 virtual base joints {BASE_JOINTS}, got {qb.shape}")
        out = np.empty((4, 4))
        K.virtual_base_pose(self.T_root_virb, qb, out)
        return out

    def tip_pose(self, q_vir: np.ndarray) -> np.ndarray:
        """``T_vir,e``: the snake tip in the root frame (4×4)."""
        pin.framesForwardKinematics(self.model, self.data, self.C @ np.asarray(q_vir, dtype=float))
        return self.data.oMf[self.fid_tip].homogeneous.copy()

    def jacobian(self, q_vir: np.ndarray, columns: np.ndarray | None = None) -> np.ndarray:
        """``J_vir`` (6×k, world-aligned) of the tip w.r.t. the selected coordinates (all 11
        by default)."""
        J = (
            pin.computeFrameJacobian(
                self.model,
                self.data,
                self.C @ np.asarray(q_vir, dtype=float),
                self.fid_tip,
                pin.LOCAL_WORLD_ALIGNED,
            )
            @ self.C
        )
        return J if columns is None else J[:, columns]
