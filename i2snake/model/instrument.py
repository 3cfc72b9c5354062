"""The 5-DOF tendon-driven instruments: alternating orthogonal hinges and a grasper.

Relative to its channel exit on the snake tip (z out of the channel), an instrument is

* a straight flexible shaft of ``deployed_length`` (a prismatic coordinate ``deploy``: the
  paper's instruments are pushed through the channel; its future axial translation),
* 5 hinges ``hinge_1 … hinge_5`` every ``hinge_spacing``, about x, y, x, y, x (Fig. 3: links
  with a round and a triangular hinge, arranged orthogonally),
* a grasper pivot one spacing after the last hinge, two jaws opening symmetrically by half the
  grasper angle each, and the tool tip ``tip`` at the end of the closed jaws.

Coordinates ``q = (hinge_1 … hinge_5)`` [rad]; ``grasp`` [rad] is the jaw opening.  The Jacobian
is 6×5 with rows ``(vx, vy, vz, ωx, ωy, ωz)``, in the channel-exit frame (``reference="base"``)
or the tip frame (``"local"``).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from i2snake.config.platform import Instrument
from i2snake.errors import InvalidInput, NameNotFound, NotWithinLimits
from i2snake.model.chain import Chain, Joint, Link, Shape, cylinder_inertia


def build_instrument_chain(
    cfg: Instrument, prefix: str = "instrument_", *, deploy_zero: float = 0.0
) -> Chain:
    """The instrument as a :class:`Chain` rooted at ``<prefix>base`` (the channel exit).

    ``deploy_zero`` [m] is the deployed length at which the prismatic ``<prefix>deploy`` joint
    reads 0 (the exported files use ``cfg.deployed_length``, so that a viewer showing every
    joint at zero shows the instrument as the simulator deploys it; its limits shift with it).
    The jaws open symmetrically by ``grasp/2`` each, away from each other."""
    rad = cfg.diameter / 2
    h = cfg.hinge_spacing
    m = 0.002  # [kg] per link
    grey = (0.55, 0.56, 0.60, 1.0)

    def body(name: str, length: float, colour=grey) -> Link:
        return Link(
            name,
            mass=m,
            com=(0, 0, length / 2),
            inertia=cylinder_inertia(m, rad, max(length, 1e-4)),
            visuals=(
                Shape(
                    "cylinder",
                    (rad, max(length - 0.0003, 1e-4)),
                    xyz=(0, 0, length / 2),
                    rgba=colour,
                ),
            ),
            collisions=(
                Shape("cylinder", (rad * 0.95, max(length - 0.0008, 1e-4)), xyz=(0, 0, length / 2)),
            ),
        )

    links = [Link(f"{prefix}base")]
    # the deployed shaft is drawn backwards from the first hinge, so it grows out of the channel
    shaft = Link(
        f"{prefix}shaft",
        mass=m,
        inertia=cylinder_inertia(m, rad, 0.01),
        visuals=(Shape("cylinder", (rad, 0.002), xyz=(0, 0, -0.001), rgba=(0.2, 0.2, 0.22, 1.0)),),
    )
    links.append(shaft)
    joints = [
        Joint(
            f"{prefix}deploy",
            "prismatic",
            f"{prefix}base",
            f"{prefix}shaft",
            xyz=(0, 0, deploy_zero),
            axis=(0, 0, 1.0),
            lower=-deploy_zero,
            upper=cfg.max_deployed_length - deploy_zero,
            velocity=0.02,
            effort=5.0,
        )
    ]
    parent = f"{prefix}shaft"
    lo, hi = cfg.hinge_limits
    for i in range(1, cfg.hinges + 1):
        axis = (1.0, 0.0, 0.0) if i % 2 == 1 else (0.0, 1.0, 0.0)
        child = f"{prefix}link_{i}"
        links.append(body(child, h))
        joints.append(
            Joint(
                f"{prefix}hinge_{i}",
                "revolute",
                parent,
                child,
                xyz=(0, 0, 0.0 if i == 1 else h),
                axis=axis,
                lower=lo,
                upper=hi,
                velocity=cfg.velocity_limit,
                effort=0.5,
            )
        )
        parent = child
    glo, ghi = cfg.grasper_limits
    jaw_colour = (0.85, 0.75, 0.25, 1.0)
    for j, sign in ((1, 1.0), (2, -1.0)):
        child = f"{prefix}jaw_{j}"
        links.append(
            Link(
                child,
                mass=m / 4,
                com=(0, 0, cfg.jaw_length / 2),
                inertia=cylinder_inertia(m / 4, rad / 2, cfg.jaw_length),
                visuals=(
                    Shape(
                        "box",
                        (rad * 1.6, rad * 0.8, cfg.jaw_length),
                        xyz=(0, sign * rad * 0.4, cfg.jaw_length / 2),
                        rgba=jaw_colour,
                    ),
                ),
                collisions=(
                    Shape(
                        "box",
                        (rad * 1.4, rad * 0.6, cfg.jaw_length * 0.9),
                        xyz=(0, sign * rad * 0.4, cfg.jaw_length / 2),
                    ),
                ),
            )
        )
        # both jaws open by grasp/2, about opposite axes: the jaw on the +y side turns
        # about −x (its tip towards +y), its partner about +x
        joints.append(
            Joint(
                f"{prefix}jaw_{j}_joint",
                "revolute",
                parent,
                child,
                xyz=(0, 0, h),
                axis=(-sign, 0.0, 0.0),
                lower=glo / 2,
                upper=ghi / 2,
                velocity=cfg.velocity_limit,
                effort=0.2,
            )
        )
    links.append(Link(f"{prefix}tip"))
    joints.append(
        Joint(f"{prefix}tip_joint", "fixed", parent, f"{prefix}tip", xyz=(0, 0, h + cfg.jaw_length))
    )
    return Chain(
        f"i2snake_{prefix.rstrip('_')}",
        tuple(links),
        tuple(joints),
        comment="generated by i2snake from the platform configuration; do not edit",
    )


class InstrumentModel:
    """Kinematics of one instrument relative to its channel exit (pinocchio).

    Args:
        cfg: The instrument configuration.
        prefix: Prefix of link and joint names (e.g. ``instrument_left_``).
    """

    def __init__(self, cfg: Instrument, prefix: str = "instrument_") -> None:
        self.cfg = cfg
        self.prefix = prefix
        self.chain = build_instrument_chain(cfg, prefix)
        self.urdf = self.chain.urdf()
        self.model = pin.buildModelFromXML(self.urdf)
        self.data = self.model.createData()
        self.hinge_names = tuple(f"{prefix}hinge_{i}" for i in range(1, cfg.hinges + 1))
        self._iq = {
            self.model.names[j]: self.model.joints[j].idx_q for j in range(1, self.model.njoints)
        }
        self._iv = {
            self.model.names[j]: self.model.joints[j].idx_v for j in range(1, self.model.njoints)
        }
        self._tip = self.model.getFrameId(f"{prefix}tip")
        # configuration() and the Jacobians' columns by index arrays (the IK calls them per tick)
        self._hinge_q = np.array([self._iq[n] for n in self.hinge_names])
        self._hinge_v = np.array([self._iv[n] for n in self.hinge_names])
        self._deploy_q = self._iq[f"{prefix}deploy"]
        self._jaw_q = np.array([self._iq[f"{prefix}jaw_1_joint"], self._iq[f"{prefix}jaw_2_joint"]])
        self.lower = np.full(cfg.hinges, cfg.hinge_limits[0])
        self.upper = np.full(cfg.hinges, cfg.hinge_limits[1])
        self.velocity_limit = np.full(cfg.hinges, cfg.velocity_limit)

    @property
    def dof(self) -> int:
        """Number of hinges (5)."""
        return self.cfg.hinges

    def configuration(
        self,
        q: np.ndarray,
        deployed: float | None = None,
        grasp: float = 0.0,
        *,
        limits: bool = False,
    ) -> np.ndarray:
        """Pinocchio configuration for hinge angles ``q`` [rad], deployed length [m], grasp [rad]."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.dof,) or not np.all(np.isfinite(q)):
            raise InvalidInput(f"expected {self.dof} finite hinge angles [rad], got {q!r}")
        d = self.cfg.deployed_length if deployed is None else float(deployed)
        if limits:
            for n, v, lo, hi in zip(self.hinge_names, q, self.lower, self.upper, strict=True):
                if not lo - 1e-12 <= v <= hi + 1e-12:
                    raise NotWithinLimits(n, float(v), float(lo), float(hi))
            if not 0.0 <= d <= self.cfg.max_deployed_length:
                raise NotWithinLimits(f"{self.prefix}deploy", d, 0.0, self.cfg.max_deployed_length)
            glo, ghi = self.cfg.grasper_limits
            if not glo <= grasp <= ghi:
                raise NotWithinLimits(f"{self.prefix}grasper", grasp, glo, ghi)
        qf = np.zeros(self.model.nq)
        qf[self._deploy_q] = d
        qf[self._hinge_q] = q
        qf[self._jaw_q] = grasp / 2
        return qf

    def urdf_joint_positions(
        self, q: np.ndarray, deployed: float | None = None, grasp: float = 0.0
    ) -> dict[str, float]:
        """Value of every movable URDF joint."""
        qf = self.configuration(q, deployed, grasp)
        return {n: float(qf[i]) for n, i in self._iq.items()}

    def tip_pose(self, q: np.ndarray, deployed: float | None = None) -> np.ndarray:
        """``T_exit_tip`` (4×4): the tool tip in the channel-exit frame."""
        pin.framesForwardKinematics(self.model, self.data, self.configuration(q, deployed))
        return self.data.oMf[self._tip].homogeneous.copy()

    def frame_pose(
        self, q: np.ndarray, frame: str, deployed: float | None = None, grasp: float = 0.0
    ) -> np.ndarray:
        """Pose of any link frame of the instrument in the channel-exit frame."""
        name = frame if frame.startswith(self.prefix) else self.prefix + frame
        if not self.model.existFrame(name):
            raise NameNotFound("instrument frame", frame, [f.name for f in self.model.frames])
        pin.framesForwardKinematics(self.model, self.data, self.configuration(q, deployed, grasp))
        return self.data.oMf[self.model.getFrameId(name)].homogeneous.copy()

    def jacobian(
        self, q: np.ndarray, deployed: float | None = None, reference: str = "base"
    ) -> np.ndarray:
        """Geometric Jacobian 6×5 of the tool tip w.r.t. the hinges."""
        ref = {"base": pin.LOCAL_WORLD_ALIGNED, "local": pin.LOCAL}.get(reference)
        if ref is None:
            raise NameNotFound("reference", reference, ("base", "local"))
        J = pin.computeFrameJacobian(
            self.model, self.data, self.configuration(q, deployed), self._tip, ref
        )
        return J[:, self._hinge_v]

    def tip_pose_and_jacobians(
        self, q: np.ndarray, deployed: float | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`tip_pose` and :meth:`jacobian` in the ``"base"`` and ``"local"`` references
        from one kinematics pass (what the IK takes per step; the three calls ran it three
        times): ``(T_exit_tip, J_base (6×5), J_local (6×5))``."""
        pin.computeJointJacobians(self.model, self.data, self.configuration(q, deployed))
        pin.updateFramePlacements(self.model, self.data)
        T = self.data.oMf[self._tip].homogeneous.copy()
        J_base = pin.getFrameJacobian(self.model, self.data, self._tip, pin.LOCAL_WORLD_ALIGNED)
        J_local = pin.getFrameJacobian(self.model, self.data, self._tip, pin.LOCAL)
        return T, J_base[:, self._hinge_v], J_local[:, self._hinge_v]
