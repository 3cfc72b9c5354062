"""Snake kinematics against independent computations: a closed-form product of rolling
joints, the rolling-without-slip construction, and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from i2snake.errors import InvalidInput, NameNotFound, NotWithinLimits
from i2snake.model.chain import homogeneous, rot_x, rot_y, rot_z

RNG_SEED = 20181


def random_q(snake, rng, n):
    return rng.uniform(snake.lower, snake.upper, size=(n, 7))


def closed_form_frames(cfg, q):
    """Vertebra frames and the tip by multiplying 4×4 matrices (no pinocchio, no URDF)."""
    r = cfg.rolling_radius
    T = homogeneous(rot_z(q[0]))
    frames = [T.copy()]
    for k in range(1, 13):
        dz = cfg.base_length if k == 1 else cfg.vertebra_pitch - 2 * r
        T = T @ homogeneous(p=(0, 0, dz))
        s, plane = (k - 1) // 4, (k - 1) % 2
        theta = 0.5 * q[1 + 2 * s + plane]  # a rolling joint turns half its section angle
        R = rot_x if k % 2 == 1 else rot_y
        T = T @ homogeneous(R(theta / 2)) @ homogeneous(p=(0, 0, 2 * r)) @ homogeneous(R(theta / 2))
        frames.append(T.copy())
    tip = T @ homogeneous(p=(0, 0, cfg.tip_length))
    return frames, tip


def test_straight_snake_is_366_mm(snake):
    tip = snake.frame_pose(np.zeros(7), "tip")
    assert np.allclose(tip[:3, :3], np.eye(3))
    assert tip[:3, 3] == pytest.approx([0, 0, 0.366], abs=1e-3)


def test_fk_matches_closed_form_product(snake):
    rng = np.random.default_rng(RNG_SEED)
    for q in random_q(snake, rng, 200):
        frames, tip = closed_form_frames(snake.cfg, q)
        fs = snake.forward(q)
        for k, T in enumerate(frames):
            assert np.abs(fs[f"vertebra_{k:02d}"] - T).max() < 1e-12
        assert np.abs(fs["tip"] - tip).max() < 1e-12


@pytest.mark.parametrize("theta", [-1.2, -0.3, 0.05, 0.7, 1.39])
def test_rolling_joint_is_two_cylinders_rolling_without_slip(snake, theta):
    """Vertebra 1 relative to vertebra 0 built from the rolling contact, not from the formula."""
    cfg = snake.cfg
    r = cfg.rolling_radius
    q = np.zeros(7)
    q[1] = 2 * theta  # proximal_A: joint 1 turns theta
    fs = snake.forward(q)
    T01 = np.linalg.inv(fs["vertebra_00"]) @ fs["vertebra_01"]
    # lower rolling centre C1 in vertebra 0; the contact direction turns by theta/2 for equal radii
    C1 = np.array([0, 0, cfg.base_length])
    u = rot_x(theta / 2) @ np.array([0, 0, 1.0])
    contact = C1 + r * u
    C2 = C1 + 2 * r * u
    assert T01[:3, 3] == pytest.approx(C2, abs=1e-15)
    assert np.allclose(T01[:3, :3], rot_x(theta), atol=1e-15)
    # the contact point is the same material point distance r from both centres, and the
    # arcs rolled on the two surfaces are equal (no slip): r·θ/2 each
    bottom_of_upper = T01 @ np.array([0, 0, -r, 1.0])  # the upper body's point that touched at θ=0
    arc_upper = r * math.acos(
        np.clip(np.dot((contact - C2) / r, (bottom_of_upper[:3] - C2) / r), -1, 1)
    )
    arc_lower = r * math.acos(np.clip(np.dot(u, [0, 0, 1.0]), -1, 1))
    assert arc_upper == pytest.approx(arc_lower, abs=1e-12)
    assert arc_lower == pytest.approx(r * abs(theta) / 2, abs=1e-12)


def test_coupling_gives_each_half_joint_a_quarter(snake):
    q = np.array([0.1, 0.8, -0.4, 0.2, 0.6, -1.0, 0.3])
    pos = snake.urdf_joint_positions(q)
    assert pos["snake_roll"] == pytest.approx(0.1)
    for k in range(1, 13):
        s, plane = (k - 1) // 4, (k - 1) % 2
        for half in "ab":
            assert pos[f"snake_j{k:02d}{half}"] == pytest.approx(q[1 + 2 * s + plane] / 4)
    # a section angle is the total bend of the section in its plane
    fs = snake.forward(np.array([0, 0.9, 0, 0, 0, 0, 0]))
    R = fs["vertebra_00"][:3, :3].T @ fs["vertebra_04"][:3, :3]
    assert math.acos((np.trace(R) - 1) / 2) == pytest.approx(0.9)


def _fd_jacobian(snake, q, frame, reference, h=1e-7):
    T0 = pin.SE3(snake.frame_pose(q, frame))
    J = np.zeros((6, 7))
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        Tp, Tm = pin.SE3(snake.frame_pose(q + dq, frame)), pin.SE3(snake.frame_pose(q - dq, frame))
        if reference == "local":
            J[:, i] = (pin.log6(T0.inverse() * Tp).vector - pin.log6(T0.inverse() * Tm).vector) / (
                2 * h
            )
        else:  # linear velocity of the origin and angular velocity, in base axes
            J[:3, i] = (Tp.translation - Tm.translation) / (2 * h)
            J[3:, i] = pin.log3(Tp.rotation @ Tm.rotation.T) / (2 * h)
    return J


@pytest.mark.parametrize("frame", ["tip", "camera", "channel_instrument_left", "vertebra_07"])
@pytest.mark.parametrize("reference", ["world", "local"])
def test_jacobians_match_finite_differences(snake, frame, reference):
    rng = np.random.default_rng(RNG_SEED + 1)
    for q in random_q(snake, rng, 5) * 0.9:
        J = snake.jacobian(q, frame, reference)
        assert J.shape == (6, 7)
        assert np.abs(J - _fd_jacobian(snake, q, frame, reference)).max() < 1e-6


def test_retroflexion_within_limits(snake):
    q = np.array([0, math.pi / 3, 0, math.pi / 3, 0, math.pi / 3, 0])  # 3 × 60° in plane A
    snake.check_q(q, limits=True)
    assert math.degrees(snake.bend_angle(q)) == pytest.approx(180.0, abs=1e-9)
    q_max = np.array([0, *([snake.upper[1], 0] * 3)])
    tip_axis = snake.frame_pose(q_max, "tip")[:3, 2]
    # the tip has turned 240°: past pointing back at the base
    assert math.degrees(math.atan2(-tip_axis[1], tip_axis[2]) % (2 * math.pi)) == pytest.approx(
        240, abs=1e-9
    )


def test_s_shape_within_limits(snake):
    q = np.array([0, 0.65, 0, -1.3, 0, 0.65, 0])
    snake.check_q(q, limits=True)
    fs = snake.forward(q)
    names = [f"vertebra_{k:02d}" for k in range(13)] + ["tip"]
    heading = np.array([math.atan2(-fs[n][1, 2], fs[n][2, 2]) for n in names])
    turns = np.diff(heading)
    # the body bends one way, then the other, then back: the curvature changes sign twice
    signs = np.sign(turns[np.abs(turns) > 1e-9])
    assert np.count_nonzero(np.diff(signs)) == 2
    lateral = np.array([fs[n][1, 3] for n in names])
    assert lateral.min() < -0.02  # 2 cm off the axis in the middle
    assert np.allclose(
        fs["tip"][:3, 2], [0, 0, 1], atol=1e-12
    )  # tip axis parallel to the base axis


def test_camera_frame_convention(snake):
    fs = snake.forward(np.zeros(7))
    cam, tip = fs["camera"], fs["tip"]
    assert np.allclose(cam[:3, 2], tip[:3, 2])  # looks along the tip axis
    assert np.allclose(cam[:3, 0], -tip[:3, 0]) and np.allclose(cam[:3, 1], -tip[:3, 1])
    assert cam[:3, 3] == pytest.approx([0, 0.004, 0.366], abs=1e-12)


def test_bad_q_is_refused(snake):
    with pytest.raises(InvalidInput):
        snake.frame_pose(np.zeros(6))
    with pytest.raises(InvalidInput):
        snake.frame_pose(np.array([np.nan] * 7))
    with pytest.raises(NotWithinLimits, match="middle_A"):
        snake.check_q(np.array([0, 0, 0, 2.0, 0, 0, 0]), limits=True)
    with pytest.raises(NameNotFound, match="valid:"):
        snake.frame_pose(np.zeros(7), "elbow")
