"""A small kinematic-tree description that is written out as URDF.

The snake, the instruments and the mounted assembly are each described once as a
:class:`Chain`; the URDF text made from it is what pinocchio builds its model from
(``pin.buildModelFromXML``) and what the simulator loads, so control and simulation share one
geometry.  An independent closed-form forward kinematics (``i2snake.model.snake``) and
PyBullet's own link frames check it in the tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal
from xml.sax.saxutils import quoteattr

import numpy as np

Vec3 = tuple[float, float, float]


def _f(x: float) -> str:
    """Full-precision text of a float (round-trips exactly)."""
    return repr(float(x))


def _v(v: Vec3) -> str:
    return " ".join(_f(x) for x in v)


@dataclass(frozen=True)
class Shape:
    """A visual or collision shape.

    Attributes:
        kind: ``cylinder`` (size = radius, length), ``box`` (size = x, y, z), ``sphere``
            (size = radius) or ``mesh`` (``mesh`` = file name, size = scale).
        xyz, rpy: Placement in the link frame [m], [rad].
    """

    kind: Literal["cylinder", "box", "sphere", "mesh"]
    size: tuple[float, ...] = ()
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.72, 1.0)
    mesh: str = ""

    def geometry_xml(self) -> str:
        """The ``<geometry>`` element."""
        if self.kind == "cylinder":
            return f'<cylinder radius="{_f(self.size[0])}" length="{_f(self.size[1])}"/>'
        if self.kind == "box":
            return f'<box size="{_v(self.size)}"/>'  # type: ignore[arg-type]
        if self.kind == "sphere":
            return f'<sphere radius="{_f(self.size[0])}"/>'
        scale = f' scale="{_v(self.size)}"' if self.size else ""  # type: ignore[arg-type]
        return f"<mesh filename={quoteattr(self.mesh)}{scale}/>"


@dataclass(frozen=True)
class Link:
    """A rigid body: mass [kg], centre of mass [m] and principal inertia [kg·m²]."""

    name: str
    mass: float = 0.0
    com: Vec3 = (0.0, 0.0, 0.0)
    inertia: Vec3 = (0.0, 0.0, 0.0)
    visuals: tuple[Shape, ...] = ()
    collisions: tuple[Shape, ...] = ()

    def xml(self) -> str:
        """The ``<link>`` element."""
        out = [f'  <link name="{self.name}">']
        # a link without <inertial> weighs 1 kg in PyBullet: frame-only links get 1 mg
        mass = self.mass if self.mass > 0 else 1e-6
        ixx, iyy, izz = self.inertia if self.mass > 0 else (1e-12, 1e-12, 1e-12)
        out.append(
            f'    <inertial><origin xyz="{_v(self.com)}" rpy="0 0 0"/>'
            f'<mass value="{_f(mass)}"/>'
            f'<inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" izz="{_f(izz)}"/>'
            "</inertial>"
        )
        for i, s in enumerate(self.visuals):
            r, g, b, a = s.rgba
            out.append(
                f'    <visual><origin xyz="{_v(s.xyz)}" rpy="{_v(s.rpy)}"/>'
                f"<geometry>{s.geometry_xml()}</geometry>"
                f'<material name="{self.name}_m{i}"><color rgba="{r} {g} {b} {a}"/></material>'
                "</visual>"
            )
        for s in self.collisions:
            out.append(
                f'    <collision><origin xyz="{_v(s.xyz)}" rpy="{_v(s.rpy)}"/>'
                f"<geometry>{s.geometry_xml()}</geometry></collision>"
            )
        out.append("  </link>")
        return "\n".join(out)


@dataclass(frozen=True)
class Joint:
    """A joint of the tree; limits in [rad] or [m], velocity in [rad/s] or [m/s], effort in
    [N·m] or [N]."""

    name: str
    kind: Literal["revolute", "prismatic", "fixed"]
    parent: str
    child: str
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    axis: Vec3 = (0.0, 0.0, 1.0)
    lower: float = 0.0
    upper: float = 0.0
    velocity: float = 1.0
    effort: float = 1.0
    damping: float = 0.0

    def xml(self) -> str:
        """The ``<joint>`` element."""
        out = [
            f'  <joint name="{self.name}" type="{self.kind}">',
            f'    <parent link="{self.parent}"/><child link="{self.child}"/>',
            f'    <origin xyz="{_v(self.xyz)}" rpy="{_v(self.rpy)}"/>',
        ]
        if self.kind != "fixed":
            out.append(f'    <axis xyz="{_v(self.axis)}"/>')
            out.append(
                f'    <limit lower="{_f(self.lower)}" upper="{_f(self.upper)}" '
                f'velocity="{_f(self.velocity)}" effort="{_f(self.effort)}"/>'
            )
            if self.damping:
                out.append(f'    <dynamics damping="{_f(self.damping)}"/>')
        out.append("  </joint>")
        return "\n".join(out)


@dataclass(frozen=True)
class Chain:
    """A tree of links and joints with a name; ``links[0]`` is the root."""

    name: str
    links: tuple[Link, ...]
    joints: tuple[Joint, ...]
    comment: str = field(default="", compare=False)

    def urdf(self) -> str:
        """The URDF document."""
        body = "\n".join([link.xml() for link in self.links] + [j.xml() for j in self.joints])
        note = f"<!-- {self.comment} -->\n" if self.comment else ""
        return f'<?xml version="1.0"?>\n{note}<robot name="{self.name}">\n{body}\n</robot>\n'

    def movable_joints(self) -> list[Joint]:
        """Non-fixed joints, in tree order."""
        return [j for j in self.joints if j.kind != "fixed"]


def cylinder_inertia(mass: float, radius: float, length: float) -> Vec3:
    """Principal inertia of a solid cylinder along z [kg·m²]."""
    ixx = mass * (3 * radius**2 + length**2) / 12.0
    return (ixx, ixx, 0.5 * mass * radius**2)


def rot_x(a: float) -> np.ndarray:
    """Rotation matrix about x by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Rotation matrix about y by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation matrix about z by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rpy_matrix(rpy: Vec3) -> np.ndarray:
    """URDF roll-pitch-yaw: ``Rz(yaw) · Ry(pitch) · Rx(roll)``."""
    return rot_z(rpy[2]) @ rot_y(rpy[1]) @ rot_x(rpy[0])


def homogeneous(R: np.ndarray | None = None, p: np.ndarray | tuple | None = None) -> np.ndarray:
    """4×4 homogeneous transform from a rotation and a translation."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def matrix_to_rpy(R: np.ndarray) -> Vec3:
    """Inverse of :func:`rpy_matrix` (roll, pitch, yaw) [rad]."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(pitch)) < 1e-12:
        roll, yaw = math.atan2(-R[1, 2], R[1, 1]), 0.0
    else:
        roll, yaw = math.atan2(R[2, 1], R[2, 2]), math.atan2(R[1, 0], R[0, 0])
    return (roll, pitch, yaw)
