"""Kinematics of the i²Snake: base roll, 12 rolling joints, 3 coupled sections, 7 DOF.

Geometry (straight snake along +z of the snake base frame):

* ``snake_roll`` turns the whole body about z at the base.
* Rolling joint k (k = 1…12) has its lower rolling centre at
  ``z_k = base_length + (k−1)·vertebra_pitch``.  Two cylinders of radius r rolling without slip
  give exactly ``T(θ) = Rot_a(θ/2) · Trans_z(2r) · Rot_a(θ/2)``; each rolling joint is therefore
  two revolute *half joints* ``snake_jKKa`` (at the lower centre) and ``snake_jKKb`` (2r
  further), each turning θ/2.
* Odd joints turn about x (plane **A**), even joints about y (plane **B**).  Section s
  (proximal, middle, distal) owns joints 4s+1 … 4s+4; its two A joints are coupled
  mechanically, and so are its two B joints.
* A **section angle** is the total bend of the section in one plane, so each of its two coupled
  rolling joints turns half of it and each half joint a quarter.

Actuated coordinates, in this order (``ACTUATED``)::

    q = (roll, proximal_A, proximal_B, middle_A, middle_B, distal_A, distal_B)   [rad]

Frames: ``snake_vertebra_00`` … ``snake_vertebra_12`` (vertebra k's frame sits at the upper
rolling centre of joint k), ``snake_tip`` (centre of the tip face, z along the body),
``snake_camera`` (OpenCV convention: z along the view, x to the image's right, y down) and
``snake_channel_<name>`` (the channel exits on the tip face).

Jacobians are geometric, 6×7, rows ``(vx, vy, vz, ωx, ωy, ωz)``: ``reference="world"`` gives
the frame origin's velocity in the snake base axes (pinocchio's ``LOCAL_WORLD_ALIGNED``),
``reference="local"`` the same in the frame's own axes (``LOCAL``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from i2snake.config.platform import PLANES, SECTION_NAMES, Snake
from i2snake.errors import InvalidInput, NameNotFound, NotWithinLimits
from i2snake.model._kernels import all_finite
from i2snake.model.chain import Chain, Joint, Link, Shape, cylinder_inertia

ACTUATED: tuple[str, ...] = ("roll", *(f"{s}_{p}" for s in SECTION_NAMES for p in PLANES))
"""Names of the 7 actuated coordinates, in the order of ``q``."""

_REFERENCE = {"world": pin.LOCAL_WORLD_ALIGNED, "local": pin.LOCAL}


def joint_axis(k: int) -> str:
    """Axis (``"x"`` or ``"y"``) of rolling joint ``k`` (1-based): x for plane A, y for B."""
    return "x" if k % 2 == 1 else "y"


def joint_section_plane(k: int) -> tuple[int, int]:
    """(section index 0..2, plane index 0 = A / 1 = B) of rolling joint ``k`` (1-based)."""
    return (k - 1) // 4, (k - 1) % 2


def actuated_index(k: int) -> int:
    """Index in ``q`` of the section angle that drives rolling joint ``k``."""
    s, p = joint_section_plane(k)
    return 1 + 2 * s + p


def closing_direction(k: int) -> np.ndarray:
    """Unit vector (x, y) of the side of the body that closes when joint ``k`` turns positive.

    A positive turn about +x tips the body towards −y; about +y, towards +x.
    """
    return np.array([0.0, -1.0]) if joint_axis(k) == "x" else np.array([1.0, 0.0])


def build_snake_chain(cfg: Snake, prefix: str = "snake_") -> Chain:
    """The snake as a :class:`Chain` (root link ``<prefix>base``)."""
    r = cfg.rolling_radius
    n = cfg.rolling_joints
    radius = cfg.outer_diameter / 2
    lo, hi = cfg.section_limits
    half_lo, half_hi = lo / 4.0, hi / 4.0
    vel_half = cfg.section_velocity_limit / 4.0
    # the virtual link between the two half joints of a rolling joint: 10 % of a vertebra, so
    # that the simulated chain has no near-massless body between two motors
    rj_mass = 0.1 * cfg.vertebra_mass

    links = [Link(f"{prefix}base")]
    joints = []

    def vertebra(k: int) -> Link:
        if k == 0:
            z0, z1 = 0.0, cfg.base_length + r
        elif k == n:
            z0, z1 = -r, cfg.tip_length
        else:
            z0, z1 = -r, cfg.vertebra_pitch - r
        length = z1 - z0
        gap = min(0.002, 0.1 * length)  # collision cylinders stop short of the contact
        mid = 0.5 * (z0 + z1)
        colour = (0.78, 0.80, 0.84, 1.0) if k % 2 == 0 else (0.62, 0.66, 0.72, 1.0)
        return Link(
            f"{prefix}vertebra_{k:02d}",
            mass=cfg.vertebra_mass,
            com=(0.0, 0.0, mid),
            inertia=cylinder_inertia(cfg.vertebra_mass, radius, length),
            visuals=(Shape("cylinder", (radius, length - 0.0005), xyz=(0, 0, mid), rgba=colour),),
            collisions=(Shape("cylinder", (radius, length - gap), xyz=(0, 0, mid)),),
        )

    links.append(vertebra(0))
    joints.append(
        Joint(
            f"{prefix}roll",
            "revolute",
            f"{prefix}base",
            f"{prefix}vertebra_00",
            axis=(0.0, 0.0, 1.0),
            lower=cfg.roll_limits[0],
            upper=cfg.roll_limits[1],
            velocity=cfg.roll_velocity_limit,
            effort=5.0,
        )
    )
    for k in range(1, n + 1):
        axis = (1.0, 0.0, 0.0) if joint_axis(k) == "x" else (0.0, 1.0, 0.0)
        parent = f"{prefix}vertebra_{k - 1:02d}"
        dz = cfg.base_length if k == 1 else cfg.vertebra_pitch - 2 * r
        mid = f"{prefix}rj{k:02d}"
        links.append(Link(mid, mass=rj_mass, inertia=cylinder_inertia(rj_mass, radius, 2 * r)))
        links.append(vertebra(k))
        common = dict(axis=axis, lower=half_lo, upper=half_hi, velocity=vel_half, effort=2.0)
        joints.append(
            Joint(f"{prefix}j{k:02d}a", "revolute", parent, mid, xyz=(0, 0, dz), **common)
        )
        joints.append(
            Joint(
                f"{prefix}j{k:02d}b",
                "revolute",
                mid,
                f"{prefix}vertebra_{k:02d}",
                xyz=(0, 0, 2 * r),
                **common,
            )
        )
    last = f"{prefix}vertebra_{n:02d}"
    links.append(Link(f"{prefix}tip"))
    joints.append(
        Joint(f"{prefix}tip_joint", "fixed", last, f"{prefix}tip", xyz=(0, 0, cfg.tip_length))
    )
    for ch in cfg.channels:
        x, y = ch.radius * math.cos(ch.angle), ch.radius * math.sin(ch.angle)
        links.append(Link(f"{prefix}channel_{ch.name}"))
        joints.append(
            Joint(
                f"{prefix}channel_{ch.name}_joint",
                "fixed",
                f"{prefix}tip",
                f"{prefix}channel_{ch.name}",
                xyz=(x, y, 0.0),
            )
        )
    cam = cfg.channel("camera")[0]
    # camera: image x = −x_tip, image y (down) = −y_tip, view = +z_tip, i.e. Rz(π); the camera
    # sits in the +y channel, so the instruments (on y = 0) enter the lower half of the image.
    links.append(Link(f"{prefix}camera"))
    joints.append(
        Joint(
            f"{prefix}camera_joint",
            "fixed",
            f"{prefix}channel_{cam.name}",
            f"{prefix}camera",
            rpy=(0.0, 0.0, math.pi),
        )
    )
    return Chain(
        "i2snake",
        tuple(links),
        tuple(joints),
        comment="generated by i2snake from the platform configuration; do not edit",
    )


@dataclass(frozen=True)
class FrameSet:
    """Poses of named frames in the snake base frame (4×4 homogeneous matrices)."""

    T: dict[str, np.ndarray]
    prefix: str = ""

    def __getitem__(self, name: str) -> np.ndarray:
        for key in (name, self.prefix + name):
            if key in self.T:
                return self.T[key]
        raise NameNotFound("frame", name, self.T)


class SnakeModel:
    """Forward kinematics and Jacobians of the 7-DOF snake (pinocchio; no PyBullet).

    Args:
        cfg: The snake configuration.
        prefix: Prefix of every link and joint name in the model and the URDF.
    """

    def __init__(self, cfg: Snake, prefix: str = "snake_") -> None:
        self.cfg = cfg
        self.prefix = prefix
        self.chain = build_snake_chain(cfg, prefix)
        self.urdf = self.chain.urdf()
        self.model = pin.buildModelFromXML(self.urdf)
        self.data = self.model.createData()
        self.lower = np.array([cfg.roll_limits[0]] + [cfg.section_limits[0]] * 6)
        self.upper = np.array([cfg.roll_limits[1]] + [cfg.section_limits[1]] * 6)
        self.velocity_limit = np.array([cfg.roll_velocity_limit] + [cfg.section_velocity_limit] * 6)
        self.C = self._coupling()
        self._frame_ids = {f.name: i for i, f in enumerate(self.model.frames)}

    # -- names ---------------------------------------------------------------------------
    @property
    def actuated_names(self) -> tuple[str, ...]:
        """Names of the actuated coordinates, in the order of ``q``."""
        return ACTUATED

    @cached_property
    def urdf_joint_names(self) -> list[str]:
        """Movable joints of the URDF (and of the pinocchio model), in tree order."""
        return [j.name for j in self.chain.movable_joints()]

    @cached_property
    def vertebra_frames(self) -> list[str]:
        """Frame names of the 13 vertebrae, base to tip."""
        return [f"{self.prefix}vertebra_{k:02d}" for k in range(self.cfg.vertebrae)]

    @cached_property
    def frame_names(self) -> list[str]:
        """The named frames: vertebrae, tip, camera and channel exits."""
        extra = ["tip", "camera"] + [f"channel_{c.name}" for c in self.cfg.channels]
        return self.vertebra_frames + [self.prefix + e for e in extra]

    def frame_id(self, name: str) -> int:
        """Pinocchio frame index of ``name`` (with or without the prefix)."""
        for key in (name, self.prefix + name):
            if key in self._frame_ids:
                return self._frame_ids[key]
        raise NameNotFound("frame", name, self.frame_names)

    # -- coordinates -----------------------------------------------------------------------
    def _coupling(self) -> np.ndarray:
        """The matrix C with ``q_full = C @ q`` (pinocchio order, nq × 7)."""
        C = np.zeros((self.model.nq, 7))
        for jid in range(1, self.model.njoints):
            name = self.model.names[jid][len(self.prefix) :]
            iq = self.model.joints[jid].idx_q
            if name == "roll":
                C[iq, 0] = 1.0
            else:
                k = int(name[1:3])
                C[iq, actuated_index(k)] = 0.25  # section angle → 2 rolling joints → 2 halves
        return C

    def check_q(self, q: np.ndarray, *, limits: bool = False) -> np.ndarray:
        """Return ``q`` as a float array of 7, raising on a bad shape, NaN or (optionally) limits."""
        q = np.asarray(q, dtype=float)
        if q.shape != (7,):
            raise InvalidInput(f"expected 7 snake coordinates {ACTUATED}, got shape {q.shape}")
        if not all_finite(q):
            raise InvalidInput(f"snake coordinates must be finite, got {q.tolist()}")
        if limits:
            for name, v, lo, hi in zip(ACTUATED, q, self.lower, self.upper, strict=True):
                if not lo - 1e-12 <= v <= hi + 1e-12:
                    raise NotWithinLimits(name, float(v), float(lo), float(hi))
        return q

    def full_configuration(self, q: np.ndarray) -> np.ndarray:
        """Pinocchio configuration (all half joints) for the actuated ``q`` [rad]."""
        return self.C @ self.check_q(q)

    def urdf_joint_positions(self, q: np.ndarray) -> dict[str, float]:
        """Value of every movable joint of the exported URDF for ``q`` [rad]."""
        qf = self.full_configuration(q)
        return {
            self.model.names[jid]: float(qf[self.model.joints[jid].idx_q])
            for jid in range(1, self.model.njoints)
        }

    def rolling_joint_angles(self, q: np.ndarray) -> np.ndarray:
        """The 12 rolling-joint angles θ_k (each = half its section angle) [rad]."""
        q = self.check_q(q)
        return np.array([0.5 * q[actuated_index(k)] for k in range(1, self.cfg.rolling_joints + 1)])

    # -- kinematics ------------------------------------------------------------------------
    def forward(self, q: np.ndarray) -> FrameSet:
        """Poses of all named frames in the snake base frame."""
        qf = self.full_configuration(q)
        pin.framesForwardKinematics(self.model, self.data, qf)
        return FrameSet(
            {n: self.data.oMf[self.frame_id(n)].homogeneous.copy() for n in self.frame_names},
            self.prefix,
        )

    def frame_pose(self, q: np.ndarray, frame: str = "tip") -> np.ndarray:
        """Pose (4×4) of one frame in the snake base frame."""
        fid = self.frame_id(frame)
        # the joints, then this one frame (of the snake's many); ``homogeneous`` is a new array
        pin.forwardKinematics(self.model, self.data, self.full_configuration(q))
        return pin.updateFramePlacement(self.model, self.data, fid).homogeneous

    def jacobian(self, q: np.ndarray, frame: str = "tip", reference: str = "world") -> np.ndarray:
        """Geometric Jacobian 6×7 of ``frame`` with respect to the actuated ``q``.

        Args:
            q: Actuated coordinates [rad].
            frame: Frame name (see :attr:`frame_names`).
            reference: ``"world"`` (snake-base axes) or ``"local"`` (the frame's own axes).
        """
        if reference not in _REFERENCE:
            raise NameNotFound("reference", reference, _REFERENCE)
        fid = self.frame_id(frame)
        qf = self.full_configuration(q)
        J = pin.computeFrameJacobian(self.model, self.data, qf, fid, _REFERENCE[reference])
        return J @ self.C

    def bend_angle(self, q: np.ndarray) -> float:
        """Angle between the base axis and the tip axis [rad] (π = fully retroflexed)."""
        z = self.frame_pose(q, "tip")[:3, 2]
        return float(math.acos(max(-1.0, min(1.0, z[2]))))
