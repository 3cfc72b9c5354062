"""Bullet's body of the platform has its named frames folded into the links that carry them
(:func:`~i2snake.sim.assembly.fold_frame_links`): the same rigid body system, fewer links."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest

from i2snake.model.chain import matrix_to_rpy, rpy_matrix
from i2snake.sim.assembly import (
    FRAME_MASS,
    fold_frame_links,
    massless_frames,
    platform_urdf,
    without_joint_stops,
    write_urdf,
)
from i2snake.sim.world import matrix_from_quat_xyzw

pytestmark = pytest.mark.sim


@pytest.fixture()
def client():
    cid = pb.connect(pb.DIRECT)
    yield cid
    pb.disconnect(cid)


def _body(client, text):
    body = pb.loadURDF(
        str(write_urdf(without_joint_stops(text), "test_fold")),
        useFixedBase=True,
        flags=pb.URDF_USE_INERTIA_FROM_FILE,
        physicsClientId=client,
    )
    joints, links = {}, {}
    for j in range(pb.getNumJoints(body, physicsClientId=client)):
        info = pb.getJointInfo(body, j, physicsClientId=client)
        joints[info[1].decode()] = (j, info[2])
        links[info[12].decode()] = j
    return body, joints, links


def _pose(client, body, li):
    st = pb.getLinkState(body, li, computeForwardKinematics=True, physicsClientId=client)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = matrix_from_quat_xyzw(st[5]), st[4]
    return T


def test_every_frame_sits_where_the_unfolded_body_has_it(platform, client):
    full = platform_urdf(platform)
    folded, frames = fold_frame_links(full)
    b0, joints0, links0 = _body(client, full)
    b1, joints1, links1 = _body(client, folded)
    # the frames are gone, every moving joint and every link with a body stays
    assert set(frames) and not set(frames) & set(links1)
    assert set(links1) | set(frames) == set(links0)
    moving0 = {n for n, (_, kind) in joints0.items() if kind != pb.JOINT_FIXED}
    moving1 = {n for n, (_, kind) in joints1.items() if kind != pb.JOINT_FIXED}
    assert moving0 == moving1
    assert {"snake_tip", "snake_camera", "snake_base", "instrument_left_tip"} <= set(frames)
    rng = np.random.default_rng(3)
    for _ in range(3):
        for n in moving0:
            v = float(rng.uniform(-0.4, 0.4))
            pb.resetJointState(b0, joints0[n][0], v, physicsClientId=client)
            pb.resetJointState(b1, joints1[n][0], v, physicsClientId=client)
        for name, (carrier, T) in frames.items():
            li = links1[carrier] if carrier in links1 else -1
            assert li != -1
            T_folded = _pose(client, b1, li) @ T
            T_unfolded = _pose(client, b0, links0[name])
            # PyBullet's own forward kinematics of both bodies (float32 joint rotations)
            assert np.abs(T_folded[:3, 3] - T_unfolded[:3, 3]).max() < 1e-6, name
            assert np.abs(T_folded[:3, :3] - T_unfolded[:3, :3]).max() < 1e-5, name
        for name in links1:  # the bodies that stay are where they were
            li0, li1 = links0[name], links1[name]
            if li1 >= 0:
                assert np.allclose(_pose(client, b1, li1), _pose(client, b0, li0), atol=1e-6)


def test_only_massless_bare_fixed_links_are_folded(platform):
    import xml.etree.ElementTree as ET

    full = platform_urdf(platform)
    _, frames = fold_frame_links(full)
    root = ET.fromstring(full)
    fixed = {j.find("child").get("link") for j in root.findall("joint") if j.get("type") == "fixed"}
    for link in root.findall("link"):
        name = link.get("name")
        mass = float(link.find("inertial/mass").get("value"))
        bare = link.find("visual") is None and link.find("collision") is None
        assert (name in frames) == (name in fixed and bare and mass <= FRAME_MASS), name
    # bodies on fixed joints with mass or geometry stay links: the F/T sensor, the handle,
    # the instruments' shafts and fixed jaws
    for body in ("ft_sensor", "handle", "instrument_left_shaft", "instrument_right_fixed_jaw"):
        assert body in fixed and body not in frames


def test_the_servo_model_weighs_what_bullet_simulates(platform, client):
    """Pinocchio's model of the unfolded URDF without the frames' inertia has the mass of
    Bullet's folded body, link for link."""
    full = platform_urdf(platform)
    folded, frames = fold_frame_links(full)
    m_pin = pin.buildModelFromXML(massless_frames(full, frames))
    m_all = pin.buildModelFromXML(full)
    body, _, links = _body(client, folded)
    bullet = sum(
        pb.getDynamicsInfo(body, li, physicsClientId=client)[0] for li in [-1, *links.values()]
    )
    pin_mass = sum(m_pin.inertias[i].mass for i in range(m_pin.njoints))
    assert pin_mass == pytest.approx(bullet, rel=1e-12)
    # (without massless_frames the models would differ by the frames' 1e-6 kg each)
    dropped = sum(m_all.inertias[i].mass for i in range(m_all.njoints)) - pin_mass
    assert dropped == pytest.approx(1e-6 * len(frames), rel=1e-6)


def test_a_folded_origin_composes_translation_and_rotation():
    text = """<robot name="r">
  <link name="a"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <link name="f"><inertial><mass value="1e-6"/><inertia ixx="1e-12" ixy="0" ixz="0" iyy="1e-12" iyz="0" izz="1e-12"/></inertial></link>
  <link name="b"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <joint name="af" type="fixed"><parent link="a"/><child link="f"/><origin xyz="0 0 1" rpy="0 0 1.5707963267948966"/></joint>
  <joint name="fb" type="revolute"><parent link="f"/><child link="b"/><origin xyz="1 0 0" rpy="0.3 0 0"/><axis xyz="1 0 0"/><limit effort="1" velocity="1" lower="-1" upper="1"/></joint>
</robot>"""
    folded, frames = fold_frame_links(text)
    assert list(frames) == ["f"] and frames["f"][0] == "a"
    assert '<link name="f"' not in folded and 'parent link="a"' in folded
    # b's joint now sits at a's (0, 0, 1) + Rz(90°)·(1, 0, 0) = (0, 1, 1), rotated Rz(90°)·Rx(0.3)
    import xml.etree.ElementTree as ET

    o = ET.fromstring(folded).find("joint[@name='fb']/origin")
    xyz = [float(x) for x in o.get("xyz").split()]
    rpy = [float(x) for x in o.get("rpy").split()]
    assert np.allclose(xyz, [0.0, 1.0, 1.0], atol=1e-12)
    R = rpy_matrix((0.0, 0.0, np.pi / 2)) @ rpy_matrix((0.3, 0.0, 0.0))
    assert np.allclose(rpy_matrix(rpy), R, atol=1e-12)
    assert np.allclose(matrix_to_rpy(R), rpy, atol=1e-12)
