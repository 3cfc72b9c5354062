"""Instrument and iiwa kinematics against closed forms and finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from i2snake.model.chain import homogeneous, rot_x, rot_y
from i2snake.model.iiwa import ArmModel, PlatformModel
from i2snake.model.instrument import InstrumentModel


def test_instrument_tip_matches_closed_form(platform):
    cfg = platform.instrument
    im = InstrumentModel(cfg, "instrument_left_")
    rng = np.random.default_rng(1)
    for q in rng.uniform(im.lower, im.upper, size=(50, 5)):
        d = rng.uniform(0, cfg.max_deployed_length)
        T = homogeneous(p=(0, 0, d))
        for i, a in enumerate(q, start=1):
            if i > 1:
                T = T @ homogeneous(p=(0, 0, cfg.hinge_spacing))
            T = T @ homogeneous(rot_x(a) if i % 2 == 1 else rot_y(a))
        T = T @ homogeneous(p=(0, 0, cfg.hinge_spacing + cfg.jaw_length))
        assert np.abs(im.tip_pose(q, d) - T).max() < 1e-12


@pytest.mark.parametrize("reference", ["base", "local"])
def test_instrument_jacobian_matches_finite_differences(platform, reference):
    im = InstrumentModel(platform.instrument)
    rng = np.random.default_rng(2)
    h = 1e-7
    for q in rng.uniform(im.lower, im.upper, size=(5, 5)):
        J = im.jacobian(q, 0.02, reference)
        T0 = pin.SE3(im.tip_pose(q, 0.02))
        fd = np.zeros((6, 5))
        for i in range(5):
            dq = h * np.eye(5)[i]
            Tp, Tm = pin.SE3(im.tip_pose(q + dq, 0.02)), pin.SE3(im.tip_pose(q - dq, 0.02))
            if reference == "local":
                fd[:, i] = (
                    pin.log6(T0.inverse() * Tp).vector - pin.log6(T0.inverse() * Tm).vector
                ) / (2 * h)
            else:
                fd[:3, i] = (Tp.translation - Tm.translation) / (2 * h)
                fd[3:, i] = pin.log3(Tp.rotation @ Tm.rotation.T) / (2 * h)
        assert np.abs(J - fd).max() < 1e-7


def test_grasper_opens_symmetrically(platform):
    im = InstrumentModel(platform.instrument)
    j1 = im.frame_pose(np.zeros(5), "jaw_1", grasp=0.8)
    j2 = im.frame_pose(np.zeros(5), "jaw_2", grasp=0.8)
    z1, z2 = j1[:3, 2], j2[:3, 2]
    assert np.degrees(np.arccos(np.clip(z1 @ z2, -1, 1))) == pytest.approx(np.degrees(0.8))


def test_arm_limits_come_from_configuration(platform):
    arm = ArmModel(platform)
    assert np.degrees(arm.model.velocityLimit) == pytest.approx([85, 85, 100, 75, 130, 135, 135])
    assert np.degrees(arm.upper) == pytest.approx([170, 120, 170, 120, 170, 120, 175])
    # link offsets 0.36 / 0.42 / 0.40 m and the 0.126 m wrist-to-flange distance
    assert arm.frame_pose(np.zeros(7), "flange")[:3, 3] == pytest.approx(
        [0, 0, 0.36 + 0.42 + 0.40 + 0.126], abs=1e-9
    )


def test_arm_and_platform_jacobians_match_finite_differences(platform):
    pm = PlatformModel(platform)
    rng = np.random.default_rng(4)
    h = 1e-7
    for _ in range(3):
        q = rng.uniform(pm.lower, pm.upper) * 0.8
        J = pm.jacobian(q, "snake_tip", "world")
        fd = np.zeros((6, 14))
        for i in range(14):
            dq = h * np.eye(14)[i]
            Tp, Tm = pm.frame_pose(q + dq), pm.frame_pose(q - dq)
            fd[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            fd[3:, i] = pin.log3(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)
        assert np.abs(J - fd).max() < 1e-6
    # the chain is the arm's snake_base frame followed by the snake
    q = rng.uniform(pm.lower, pm.upper)
    expect = pm.arm.frame_pose(q[:7], "snake_base") @ pm.snake.frame_pose(q[7:], "tip")
    assert np.abs(pm.frame_pose(q, "snake_tip") - expect).max() < 1e-12


def test_elbow_is_base_of_joint_5(platform):
    arm = ArmModel(platform)
    assert arm.elbow_position(np.zeros(7)) == pytest.approx([0, 0, 0.36 + 0.42 + 0.1845], abs=1e-9)
    # it moves with joint 1 only through its distance from the axis
    q = np.zeros(7)
    q[1] = 0.5
    p = arm.elbow_position(q)
    q[0] = 1.0
    p2 = arm.elbow_position(q)
    assert np.hypot(p[0], p[1]) == pytest.approx(np.hypot(p2[0], p2[1]))


def test_platform_model_refuses_bad_coordinates(platform):
    """A NaN or a wrong length is an InvalidInput, not a NaN pose or numpy's shape error."""
    from i2snake.errors import InvalidInput, NameNotFound

    pm = PlatformModel(platform)
    q = np.zeros(14)
    q[9] = np.nan
    for bad in (q, np.zeros(13)):
        with pytest.raises(InvalidInput):
            pm.frame_pose(bad)
        with pytest.raises(InvalidInput):
            pm.jacobian(bad)
    with pytest.raises(NameNotFound):
        pm.jacobian(np.zeros(14), reference="base")
