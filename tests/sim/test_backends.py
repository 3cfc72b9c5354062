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


def _ft_world(ent, script=(), noise=0.0):
    dev = dataclasses.replace(
        ent.devices,
        force_sensor=dataclasses.replace(
            ent.devices.force_sensor, script=list(script), noise=noise
        ),
    )
    return World(dataclasses.replace(ent, devices=dev), seed=5)


def test_the_sim_f_t_sensor_gives_8_samples_per_step_at_the_sub_step_times(ent):
    """A key point at 10.5 ms, inside the step from 10 to 11 ms: the samples of that step
    before 10.5 ms carry the old wrench, from 10.5 ms on the new one."""
    script = [WrenchPoint(t=0.0, force=(1.0, 0.0, 0.0)), WrenchPoint(t=0.0105, force=(3.0, 0, 0))]
    with _ft_world(ent, script) as w:
        ft = w.backends().force_sensor
        assert ft.rate == 8000.0
        w.step(10)
        ft.read_block(64)  # up to 10 ms
        w.step()
        b = ft.read_block(64)
        assert len(b) == 8 and b.complete and b.dropped == 0 and b.t_read == pytest.approx(0.011)
        np.testing.assert_allclose(b.t, 0.010 + np.arange(1, 9) / 8000, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(b.wrench[:, 0], [1, 1, 1, 3, 3, 3, 3, 3])
        assert ft.read().t == b.t[-1] and ft.read().force[0] == 3.0  # read(): the newest
        for _ in range(5):  # every step, 8 more, contiguous
            w.step()
            nxt = ft.read_block(64)
            assert len(nxt) == 8 and nxt.t[0] == pytest.approx(b.t[-1] + 1 / 8000, abs=1e-12)
            b = nxt


def test_a_time_source_is_sampled_at_each_sample_time_and_noise_is_per_sample(ent):
    from i2snake.teleop.scripts import WrenchScript

    ramp = WrenchScript.load(
        "ramp.csv", "t,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,0\n1,1000,0,0,0,0,0\n"
    )  # 1 N per ms
    with _ft_world(ent) as w:
        ft = w.backends().force_sensor
        ft.set_source(ramp)
        w.step(3)
        b = ft.read_block(64)
        np.testing.assert_allclose(b.wrench[:, 0], b.t * 1000.0, atol=1e-9)
        assert len(b) == 24 + 1  # the sample at 0 s and 8 per step
    with _ft_world(ent, noise=0.5) as w:
        ft = w.backends().force_sensor
        w.step(200)
        b = ft.read_block(256)
        assert b.wrench[:, :3].std() == pytest.approx(0.5, rel=0.1)
        assert b.wrench[:, 3:].std() == pytest.approx(0.005, rel=0.1)
        assert len(np.unique(b.wrench[:, 0])) == len(b)  # each sample its own noise


def test_samples_beyond_the_sim_sensor_queue_are_dropped_and_counted(ent):
    from i2snake.sim.devices import SIM_FT_QUEUE

    with _ft_world(ent) as w:
        ft = w.backends().force_sensor
        ft.read_block(8)
        w.step(100)  # 800 samples, not read
        b = ft.read_block(16)
        assert len(b) == 16 and b.dropped == 800 - 16
        assert b.t[-1] == pytest.approx(0.1) and np.all(np.diff(b.t) > 0)
        w.step(1)
        assert ft.read_block(4).dropped == 4  # the bound: the oldest 4 of 8
        steps = SIM_FT_QUEUE // 8 + 40  # 320 samples more than the queue
        w.step(steps)
        b = ft.read_block(SIM_FT_QUEUE)
        assert len(b) == SIM_FT_QUEUE and b.dropped == 320
        assert b.t[-1] == pytest.approx(0.101 + steps * 1e-3)


def test_a_manual_wrench_applies_from_the_next_sample_on(ent):
    with _ft_world(ent) as w:
        ft = w.backends().force_sensor
        w.step(2)
        ft.set_manual(np.array([0, 0, 5.0, 0, 0, 0]))
        w.step(1)
        b = ft.read_block(64)
        np.testing.assert_array_equal(b.wrench[:, 2], [0.0] * 17 + [5.0] * 8)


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
