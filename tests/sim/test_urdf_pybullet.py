"""The exported URDFs, loaded by PyBullet, agree with the pinocchio models (the only kinematics
used for control) on every link frame.

PyBullet's wheels turn joint angles into link rotations in single precision (shown by
``test_pybullet_joint_rotations_are_single_precision``), so agreement is bounded by float32
round-off over 25 joints: we require 1e-7 m and 2e-6 rad.  The double-precision check of the
same kinematics against an independent closed form is in ``tests/unit/test_snake_kinematics.py``
(1e-12).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pybullet as pb
import pybullet_data
import pytest

from i2snake.model.iiwa import ARM_JOINTS, PlatformModel
from i2snake.model.urdf import export_urdfs

pytestmark = pytest.mark.sim
# float32 round-off of PyBullet's joint rotations, 25 joints deep (float32 eps = 1.2e-7 per joint)
PYBULLET_TOL = 1e-7  # [m]
PYBULLET_ROT_TOL = 2e-6  # [rad]


@pytest.fixture()
def client():
    cid = pb.connect(pb.DIRECT)
    yield cid
    pb.disconnect(cid)


@pytest.fixture(scope="module")
def urdfs(platform, tmp_path_factory):
    return export_urdfs(platform, tmp_path_factory.mktemp("urdf"))


def _maps(body, cid):
    joints, links = {}, {}
    for j in range(pb.getNumJoints(body, physicsClientId=cid)):
        info = pb.getJointInfo(body, j, physicsClientId=cid)
        joints[info[1].decode()] = j
        links[info[12].decode()] = j
    return joints, links


def _rot_err(R1, R2):
    """Angle of R1ᵀ·R2 [rad] (log map: accurate for tiny angles, unlike acos of the trace)."""
    return float(np.linalg.norm(pin.log3(R1.T @ R2)))


def test_snake_fk_matches_pybullet_link_frames(snake, urdfs, client):
    body = pb.loadURDF(str(urdfs["snake"]), useFixedBase=True, physicsClientId=client)
    joints, links = _maps(body, client)
    assert set(snake.urdf_joint_names) <= set(joints)
    rng = np.random.default_rng(7)
    worst_p = worst_r = 0.0
    for q in rng.uniform(snake.lower, snake.upper, size=(1000, 7)):
        for name, value in snake.urdf_joint_positions(q).items():
            pb.resetJointState(body, joints[name], value, physicsClientId=client)
        fs = snake.forward(q)
        names = snake.frame_names
        states = pb.getLinkStates(
            body, [links[n] for n in names], computeForwardKinematics=True, physicsClientId=client
        )
        for n, st in zip(names, states, strict=True):
            p = np.array(st[4])  # URDF link frame, not the centre of mass
            R = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
            worst_p = max(worst_p, np.abs(p - fs[n][:3, 3]).max())
            worst_r = max(worst_r, _rot_err(R, fs[n][:3, :3]))
    print(f"pinocchio vs PyBullet over 1000 configurations: {worst_p:.2e} m, {worst_r:.2e} rad")
    assert worst_p < PYBULLET_TOL, worst_p
    assert worst_r < PYBULLET_ROT_TOL, worst_r


def test_assembly_matches_platform_model(platform, urdfs, client):
    pm = PlatformModel(platform)
    body = pb.loadURDF(str(urdfs["assembly"]), useFixedBase=True, physicsClientId=client)
    joints, links = _maps(body, client)
    rng = np.random.default_rng(8)
    for _ in range(50):
        q = rng.uniform(pm.lower, pm.upper)
        for name, v in zip(ARM_JOINTS, q[:7], strict=True):
            pb.resetJointState(body, joints[name], v, physicsClientId=client)
        for name, v in pm.snake.urdf_joint_positions(q[7:]).items():
            pb.resetJointState(body, joints[name], v, physicsClientId=client)
        for frame in ("snake_tip", "snake_camera", "handle", "ft_sensor"):
            st = pb.getLinkState(
                body, links[frame], computeForwardKinematics=True, physicsClientId=client
            )
            T = pm.frame_pose(q, frame)
            assert np.abs(np.array(st[4]) - T[:3, 3]).max() < PYBULLET_TOL
            R = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
            assert _rot_err(R, T[:3, :3]) < PYBULLET_ROT_TOL
    # the instruments hang at their channel exits
    st = pb.getLinkState(
        body, links["instrument_left_base"], computeForwardKinematics=True, physicsClientId=client
    )
    assert (
        np.abs(np.array(st[4]) - pm.frame_pose(q, "snake_channel_instrument_left")[:3, 3]).max()
        < PYBULLET_TOL
    )


def test_vendored_iiwa_has_pybullet_datas_kinematics(platform, client):
    """Only the limits differ from pybullet_data's description: same frames for the same q."""
    ours = pb.loadURDF(str(platform.arm.urdf_path), useFixedBase=True, physicsClientId=client)
    theirs = pb.loadURDF(
        pybullet_data.getDataPath() + "/kuka_iiwa/model.urdf",
        [0, 0, 0],
        useFixedBase=True,
        physicsClientId=client,
    )
    rng = np.random.default_rng(9)
    for q in rng.uniform(-2, 2, size=(20, 7)):
        for b in (ours, theirs):
            for j in range(7):
                pb.resetJointState(b, j, q[j], physicsClientId=client)
        a = pb.getLinkState(ours, 6, computeForwardKinematics=True, physicsClientId=client)
        b = pb.getLinkState(theirs, 6, computeForwardKinematics=True, physicsClientId=client)
        assert np.allclose(a[4], b[4], atol=1e-12)
    vmax = [pb.getJointInfo(ours, j, physicsClientId=client)[11] for j in range(7)]
    assert np.degrees(vmax) == pytest.approx([85, 85, 100, 75, 130, 135, 135])


def test_pybullet_joint_rotations_are_single_precision(tmp_path, client):
    """Why the tolerance above is not 1e-9: one exact revolute joint, turned by 0.7 rad, comes
    back from PyBullet with float32 round-off (a few 1e-8), not float64's (1e-16)."""
    urdf = tmp_path / "one.urdf"
    inertial = '<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>'
    urdf.write_text(
        f'<robot name="one"><link name="a">{inertial}</link><link name="b">{inertial}</link>'
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="1 0 0"/>'
        '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint></robot>'
    )
    body = pb.loadURDF(str(urdf), useFixedBase=True, physicsClientId=client)
    pb.resetJointState(body, 0, 0.7, physicsClientId=client)
    quat = pb.getLinkState(body, 0, computeForwardKinematics=True, physicsClientId=client)[5]
    err = abs(quat[0] - math.sin(0.35))
    assert 1e-10 < err < 1e-7, err


def _pin_frames(text: str, values: dict[str, float], frames: list[str]) -> dict[str, np.ndarray]:
    model = pin.buildModelFromXML(text)
    data = model.createData()
    q = pin.neutral(model)
    for name, v in values.items():
        q[model.joints[model.getJointId(name)].idx_q] = v
    pin.framesForwardKinematics(model, data, q)
    return {f: data.oMf[model.getFrameId(f)].homogeneous for f in frames}


def test_exported_assembly_at_zero_is_the_simulators_platform(platform, urdfs):
    """Every joint of the exported file at zero (and any hinge angles) puts the instruments
    where the simulator's own URDF has them: the deploy joint reads 0 at the configured
    deployed length (it was 10 mm short, the shaft not deployed)."""
    from i2snake.sim.assembly import platform_urdf

    sim_text = platform_urdf(platform)
    exported = urdfs["assembly"].read_text(encoding="utf-8")
    frames = [f"instrument_left_link_{i}" for i in range(1, 6)] + ["instrument_right_link_5"]
    rng = np.random.default_rng(10)
    lo, hi = platform.instrument.hinge_limits
    for _ in range(10):
        values = {
            f"instrument_{side}_hinge_{i}": float(rng.uniform(lo, hi))
            for side in ("left", "right")
            for i in range(1, 6)
        }
        ours = _pin_frames(exported, values, frames)
        sims = _pin_frames(sim_text, values, frames)
        for f in frames:
            assert np.abs(ours[f] - sims[f]).max() < 1e-12, f


def test_exported_jaws_open_away_from_each_other(platform, urdfs):
    text = urdfs["instrument"].read_text(encoding="utf-8")
    L = platform.instrument.jaw_length
    ys = {}
    for grasp in (0.0, 0.6):
        half = {"instrument_jaw_1_joint": grasp / 2, "instrument_jaw_2_joint": grasp / 2}
        f = _pin_frames(text, half, ["instrument_link_5", "instrument_jaw_1", "instrument_jaw_2"])
        base = np.linalg.inv(f["instrument_link_5"])
        for j in (1, 2):  # the jaw's far end, in the last link's frame
            ys[grasp, j] = (base @ f[f"instrument_jaw_{j}"] @ np.array([0, 0, L, 1.0]))[1]
    assert ys[0.6, 1] > ys[0.0, 1] + 0.2 * L  # jaw 1 (the +y side) opens towards +y
    assert ys[0.6, 2] < ys[0.0, 2] - 0.2 * L
