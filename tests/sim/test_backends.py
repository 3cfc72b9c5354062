"""Every sim device passes the backend contract (the same check the real drivers pass)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from i2snake.backends.base import Pedal
from i2snake.config.scene import MasterPoint, PedalPoint, WrenchPoint
from i2snake.sim import World
from i2snake.testing import check_backend

pytestmark = pytest.mark.sim


@pytest.fixture()
def world(ent):
    dev = dataclasses.replace(
        ent.devices,
        force_sensor=dataclasses.replace(
            ent.devices.force_sensor,
            script=[
                WrenchPoint(t=0.0, force=(0.0, 0.0, 0.0)),
                WrenchPoint(t=0.05, force=(2.0, 0.0, -1.0), torque=(0.0, 0.1, 0.0)),
            ],
        ),
        master=dataclasses.replace(
            ent.devices.master,
            script=[
                MasterPoint(t=0.0, xyz=(0.0, 0.0, 0.0)),
                MasterPoint(t=1.0, xyz=(0.1, 0.0, 0.0), rpy=(0.0, 0.0, 0.2), grip=0.5),
            ],
        ),
        pedals=dataclasses.replace(
            ent.devices.pedals, script=[PedalPoint(t=0.02, held=["teleop"])]
        ),
    )
    with World(dataclasses.replace(ent, devices=dev)) as w:
        yield w


@pytest.mark.parametrize(
    "role",
    [
        "snake",
        "arm",
        "force_sensor",
        "master",
        "pedals",
        "camera",
        "instrument_left",
        "instrument_right",
    ],
)
def test_every_sim_device_passes_check_backend(world, role):
    dev = world.backends()
    if role.startswith("instrument"):
        b = next(i for i in dev.instruments if i.instrument == role)
    else:
        b = getattr(dev, role)
    check_backend(b, advance=lambda: world.step(10))
    assert b.closed


def test_scripted_devices_follow_their_scripts(world):
    dev = world.backends()
    world.run(0.5)
    w = dev.force_sensor.read()
    assert np.allclose(w.force, [2.0, 0.0, -1.0]) and np.allclose(w.torque, [0.0, 0.1, 0.0])
    m = dev.master.read()
    assert np.allclose(m.T_tracker_master[:3, 3], [0.05, 0.0, 0.0], atol=1e-9)
    assert m.grip == pytest.approx(0.25)
    assert dev.pedals.read().held == frozenset({Pedal.TELEOP})


def test_arm_session_and_limits(ent):
    from i2snake.backends.base import ArmSession, LinkQuality
    from i2snake.errors import NotWithinLimits

    # a sideways sweep of the arm would push the snake through the phantom: free space here
    world = World(dataclasses.replace(ent, phantom=dataclasses.replace(ent.phantom, enabled=False)))
    arm = world.backends().arm
    s = arm.read()
    assert s.session is ArmSession.COMMANDING_ACTIVE and s.quality is LinkQuality.EXCELLENT
    arm.command(s.position)
    jump = s.position.copy()
    jump[0] += arm.velocity_limit[0] * arm.command_period * 3
    with pytest.raises(NotWithinLimits):
        arm.command(jump)
    # a legal 1 kHz ramp moves the joint at (about) the commanded speed
    q = s.position.copy()
    for _ in range(200):
        q[0] += 0.9 * arm.velocity_limit[0] * arm.command_period
        arm.command(q)
        world.step()
    world.step(50)
    assert arm.read().position[0] == pytest.approx(q[0], abs=1e-3)
    world.close()


def test_a_hand_on_the_handle_loads_the_arm_joints(world):
    # the scripted push does not move the stiff, position-controlled arm, but its motors hold
    # against it: the measured torques change by −Jᵀ·w (PyBullet's own Jacobian of the sensor)
    import pybullet as pb

    arm = world.backends().arm
    world.run(0.03)  # settled, before the push starts at 0.05 s
    tau0 = arm.read().effort.copy()
    q0 = arm.read().position.copy()
    world.run(0.2)
    tau1 = arm.read().effort
    w = world.applied_wrench_in_sensor
    assert np.abs(w).max() > 0.5  # the script is pushing
    np.testing.assert_allclose(arm.read().position, q0, atol=1e-9)
    c, body = world.client, world.robot
    movable = [
        i
        for i in range(pb.getNumJoints(body, physicsClientId=c))
        if pb.getJointInfo(body, i, physicsClientId=c)[2] != pb.JOINT_FIXED
    ]
    qs = [pb.getJointState(body, i, physicsClientId=c)[0] for i in movable]
    J_lin, J_ang = pb.calculateJacobian(
        body,
        world.ft_link,
        [0.0, 0.0, 0.0],
        qs,
        [0.0] * len(qs),
        [0.0] * len(qs),
        physicsClientId=c,
    )
    R = world.ground_truth_T_world("ft_sensor")[:3, :3]
    gen = np.array(J_lin).T @ (R @ w[:3]) + np.array(J_ang).T @ (R @ w[3:])
    arm_cols = [movable.index(i) for i in world.arm_idx]
    # (to 0.02 N·m: the snake settles meanwhile; a wrong sign or frame would be off by ~1 N·m)
    np.testing.assert_allclose(tau0 - tau1, gen[arm_cols], atol=0.02)
    assert np.abs(tau1 - tau0).max() > 0.1
