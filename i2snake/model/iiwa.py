"""The KUKA LBR iiwa 14 R820 and the frames it carries: flange → F/T sensor → handle → snake.

The frames are chained so (the snake base is given relative to the handle), but not the load:
as in the paper the snake is carried by the flange-side mount, so the sensor measures the hand
on the handle and not the snake's weight (the simulated sensor reports the hand's wrench).

The arm comes from the vendored ``assets/iiwa14/model.urdf`` (pybullet_data's description:
link offsets 0.36 / 0.42 / 0.40 m), with KUKA's joint, velocity and torque limits taken from the
platform configuration (the file's ``velocity="10"`` is wrong and is not used).

Frames added to the arm model (all from configuration):

* ``flange``      — the media flange, on ``lbr_iiwa_link_7``;
* ``ft_sensor``   — the sensing frame of the ATI Mini40;
* ``handle``      — the centre of the hand grip;
* ``snake_base``  — the snake's base frame (origin of its roll axis).
"""

from __future__ import annotations

import re
from functools import cached_property

import numpy as np
import pinocchio as pin

from i2snake.config.platform import Arm, Mount, Platform, Pose
from i2snake.errors import InvalidInput, NameNotFound, NotWithinLimits
from i2snake.model._kernels import all_finite
from i2snake.model.chain import Joint, Link, Shape, cylinder_inertia, homogeneous, rpy_matrix
from i2snake.model.snake import SnakeModel

ARM_JOINTS = tuple(f"lbr_iiwa_joint_{i}" for i in range(1, 8))
ARM_TIP_LINK = "lbr_iiwa_link_7"
MOUNT_FRAMES = ("flange", "ft_sensor", "handle", "snake_base")


def pose_matrix(p: Pose) -> np.ndarray:
    """4×4 matrix of a configuration :class:`Pose`."""
    return homogeneous(rpy_matrix(p.rpy), np.array(p.xyz))


def mount_chain(arm: Arm, mount: Mount) -> tuple[list[Link], list[Joint]]:
    """Links and fixed joints from ``lbr_iiwa_link_7`` to ``snake_base``."""
    d_ft, t_ft = mount.ft_sensor_size
    d_h, l_h = mount.handle_size
    m_ft, m_h = 0.05, 0.30
    links = [
        Link("flange"),
        Link(
            "ft_sensor",
            mass=m_ft,
            com=(0, 0, -t_ft / 2),
            inertia=cylinder_inertia(m_ft, d_ft / 2, t_ft),
            visuals=(
                Shape(
                    "cylinder", (d_ft / 2, t_ft), xyz=(0, 0, -t_ft / 2), rgba=(0.75, 0.75, 0.78, 1)
                ),
            ),
            collisions=(Shape("cylinder", (d_ft / 2, t_ft), xyz=(0, 0, -t_ft / 2)),),
        ),
        Link(
            "handle",
            mass=m_h,
            inertia=cylinder_inertia(m_h, d_h / 2, l_h),
            visuals=(Shape("cylinder", (d_h / 2, l_h), rgba=(0.15, 0.35, 0.75, 1)),),
            collisions=(Shape("cylinder", (d_h / 2, l_h)),),
        ),
        Link("snake_mount"),
    ]
    joints = [
        Joint(
            "flange_joint", "fixed", ARM_TIP_LINK, "flange", xyz=arm.flange.xyz, rpy=arm.flange.rpy
        ),
        Joint(
            "ft_sensor_joint",
            "fixed",
            "flange",
            "ft_sensor",
            xyz=mount.ft_sensor.xyz,
            rpy=mount.ft_sensor.rpy,
        ),
        Joint(
            "handle_joint",
            "fixed",
            "ft_sensor",
            "handle",
            xyz=mount.handle.xyz,
            rpy=mount.handle.rpy,
        ),
        Joint(
            "snake_mount_joint",
            "fixed",
            "handle",
            "snake_mount",
            xyz=mount.snake_base.xyz,
            rpy=mount.snake_base.rpy,
        ),
    ]
    return links, joints


def arm_urdf_body(arm: Arm) -> str:
    """The ``<link>``/``<joint>`` elements of the arm URDF (without ``<robot>``), with the
    configured limits written in."""
    text = arm.urdf_path.read_text(encoding="utf-8")
    for i, name in enumerate(ARM_JOINTS):
        lo, hi = arm.joint_limits[i]
        pat = re.compile(r'(<joint name="' + re.escape(name) + r'".*?<limit )[^/]*(/>)', re.S)
        text, n = pat.subn(
            lambda m, i=i, lo=lo, hi=hi: (
                f'{m.group(1)}effort="{arm.torque_limits[i]!r}" lower="{lo!r}" upper="{hi!r}" '
                f'velocity="{arm.velocity_limits[i]!r}"{m.group(2)}'
            ),
            text,
        )
        if n != 1:
            raise InvalidInput(f"{arm.urdf_path}: joint {name} with a <limit> not found")
    start = text.index(">", text.index("<robot")) + 1
    return text[start : text.rindex("</robot>")]


class ArmModel:
    """Kinematics of the iiwa with its mount frames (pinocchio).

    Args:
        platform: The platform configuration (arm and mount sections are used).
    """

    def __init__(self, platform: Platform) -> None:
        self.cfg = platform.arm
        links, joints = mount_chain(platform.arm, platform.mount)
        extra = "\n".join([link.xml() for link in links] + [j.xml() for j in joints])
        self.urdf = (
            '<?xml version="1.0"?>\n<robot name="lbr_iiwa_mounted">'
            + arm_urdf_body(platform.arm)
            + extra
            + "\n</robot>\n"
        )
        self.model = pin.buildModelFromXML(self.urdf)
        self.data = self.model.createData()
        names = [self.model.names[i] for i in range(1, self.model.njoints)]
        if tuple(names) != ARM_JOINTS:
            raise InvalidInput(f"{self.cfg.urdf_path}: expected joints {ARM_JOINTS}, got {names}")
        self.lower = np.array([lo for lo, _ in self.cfg.joint_limits])
        self.upper = np.array([hi for _, hi in self.cfg.joint_limits])
        self.velocity_limit = np.array(self.cfg.velocity_limits)
        self.model.lowerPositionLimit = self.lower.copy()
        self.model.upperPositionLimit = self.upper.copy()
        self.model.velocityLimit = self.velocity_limit.copy()
        self._fid = {f.name: i for i, f in enumerate(self.model.frames)}
        alias = {"snake_base": "snake_mount"}
        self.frame_ids = {n: self._fid[alias.get(n, n)] for n in MOUNT_FRAMES}
        self.frame_ids.update(
            {f"lbr_iiwa_link_{i}": self._fid[f"lbr_iiwa_link_{i}"] for i in range(8)}
        )

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The 7 arm joints, base to flange."""
        return ARM_JOINTS

    def frame_id(self, name: str) -> int:
        """Pinocchio frame index of a named frame."""
        try:
            return self.frame_ids[name]
        except KeyError:
            raise NameNotFound("arm frame", name, self.frame_ids) from None

    def check_q(self, q: np.ndarray, *, limits: bool = False) -> np.ndarray:
        """Return ``q`` as 7 floats; raise on a bad shape, NaN or (optionally) a limit."""
        q = np.asarray(q, dtype=float)
        if q.shape != (7,) or not all_finite(q):
            raise InvalidInput(f"expected 7 finite arm joint values [rad], got {q!r}")
        if limits:
            for n, v, lo, hi in zip(ARM_JOINTS, q, self.lower, self.upper, strict=True):
                if not lo - 1e-12 <= v <= hi + 1e-12:
                    raise NotWithinLimits(n, float(v), float(lo), float(hi))
        return q

    def frame_pose(self, q: np.ndarray, frame: str = "snake_base") -> np.ndarray:
        """Pose (4×4) of a frame in the arm base (``lbr_iiwa_link_0``) frame."""
        fid = self.frame_id(frame)
        # the joints' placements, then this one frame's (not every frame of the model: this
        # runs a few times per control tick); ``homogeneous`` is a new array, the caller's own
        pin.forwardKinematics(self.model, self.data, self.check_q(q))
        return pin.updateFramePlacement(self.model, self.data, fid).homogeneous

    def frame_poses(self, q: np.ndarray, frames: tuple[str, ...]) -> list[np.ndarray]:
        """Poses (4×4, arm base frame) of several frames at one ``q``: one forward kinematics."""
        fids = [self.frame_id(f) for f in frames]
        pin.forwardKinematics(self.model, self.data, self.check_q(q))
        return [pin.updateFramePlacement(self.model, self.data, fid).homogeneous for fid in fids]

    def jacobian(
        self, q: np.ndarray, frame: str = "snake_base", reference: str = "world"
    ) -> np.ndarray:
        """Geometric Jacobian 6×7 of ``frame``; ``reference`` is ``"world"`` or ``"local"``."""
        ref = {"world": pin.LOCAL_WORLD_ALIGNED, "local": pin.LOCAL}.get(reference)
        if ref is None:
            raise NameNotFound("reference", reference, ("world", "local"))
        return pin.computeFrameJacobian(
            self.model, self.data, self.check_q(q), self.frame_id(frame), ref
        )

    def elbow_position(self, q: np.ndarray) -> np.ndarray:
        """Position of the 'elbow' (the base of joint 5, as in Fig. 8d of the paper) [m]."""
        pin.forwardKinematics(self.model, self.data, self.check_q(q))  # joints only: no frames
        return self.data.oMi[5].translation.copy()


class PlatformModel:
    """The arm and the snake as one serial chain (iiwa 7 + snake 7 = 14 actuated DOF).

    Coordinates ``q = (q_arm[7], q_snake[7])``; the snake's half joints are expanded through
    its coupling matrix.  Used by the whole-chain IK baselines and by the simulator.
    """

    def __init__(self, platform: Platform) -> None:
        self.platform = platform
        self.arm = ArmModel(platform)
        self.snake = SnakeModel(platform.snake)
        fid = self.arm.frame_id("snake_base")
        self.model = pin.appendModel(self.arm.model, self.snake.model, fid, pin.SE3.Identity())
        self.data = self.model.createData()
        self.C = np.zeros((self.model.nq, 14))
        self.C[:7, :7] = np.eye(7)
        self.C[7:, 7:] = self.snake.C
        self.lower = np.concatenate([self.arm.lower, self.snake.lower])
        self.upper = np.concatenate([self.arm.upper, self.snake.upper])
        self.velocity_limit = np.concatenate([self.arm.velocity_limit, self.snake.velocity_limit])
        self._fid = {f.name: i for i, f in enumerate(self.model.frames)}

    @cached_property
    def actuated_names(self) -> tuple[str, ...]:
        """The 14 actuated coordinates: arm joints then snake coordinates."""
        return ARM_JOINTS + tuple(f"snake_{n}" for n in self.snake.actuated_names)

    def frame_id(self, name: str) -> int:
        """Frame index in the combined model (``snake_tip``, ``snake_base``, ``flange``…)."""
        alias = {"snake_base": "snake_mount"}
        name = alias.get(name, name)
        if name not in self._fid:
            raise NameNotFound("frame", name, self._fid)
        return self._fid[name]

    def check_q(self, q: np.ndarray) -> np.ndarray:
        """Return ``q`` as 14 floats (arm 7, snake 7); raise on a bad shape or a NaN."""
        q = np.asarray(q, dtype=float)
        if q.shape != (14,) or not all_finite(q):
            raise InvalidInput(
                f"expected 14 finite coordinates (arm 7, snake 7), got shape {q.shape}"
                + ("" if q.shape != (14,) else f": {q.tolist()}")
            )
        return q

    def frame_pose(self, q: np.ndarray, frame: str = "snake_tip") -> np.ndarray:
        """Pose (4×4) of a frame in the arm base frame."""
        q = self.check_q(q)
        pin.framesForwardKinematics(self.model, self.data, self.C @ q)
        return self.data.oMf[self.frame_id(frame)].homogeneous.copy()

    def jacobian(
        self, q: np.ndarray, frame: str = "snake_tip", reference: str = "world"
    ) -> np.ndarray:
        """Geometric Jacobian 6×14 of ``frame`` w.r.t. the 14 actuated coordinates."""
        refs = {"world": pin.LOCAL_WORLD_ALIGNED, "local": pin.LOCAL}
        if reference not in refs:
            raise NameNotFound("reference frame", reference, refs)
        ref = refs[reference]
        q = self.check_q(q)
        J = pin.computeFrameJacobian(self.model, self.data, self.C @ q, self.frame_id(frame), ref)
        return J @ self.C
