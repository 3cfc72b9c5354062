"""The runtime's compiled checks agree with the numpy expressions they replace."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from i2snake.backends.base import JointActuators, JointState
from i2snake.errors import InvalidInput, NotWithinLimits
from i2snake.runtime._kernels import limit_step, se3_translation_limit
from i2snake.runtime.teleop import _se3_step_limit


def _limit_numpy(q, q_old, lo, hi, vmax, dt):
    clipped = np.minimum(np.maximum(q, lo), hi)
    dq = vmax * dt
    return q_old + np.minimum(np.maximum(clipped - q_old, -dq), dq), bool(
        (np.abs(clipped - q) > 1e-9).any()
    )


def test_limit_step_is_the_numpy_clip_bit_for_bit():
    rng = np.random.default_rng(3)
    lo, hi, vmax = -np.ones(7), np.ones(7), np.linspace(0.5, 2.0, 7)
    for _ in range(200):
        q_old = rng.uniform(-1, 1, 7)
        q = q_old + rng.normal(0, 0.01, 7) * rng.choice([0.1, 1.0, 100.0])
        want, want_clip = _limit_numpy(q, q_old, lo, hi, vmax, 1e-3)
        out = np.empty(7)
        assert limit_step(q, q_old, lo, hi, vmax, 1e-3, out) == want_clip
        assert np.array_equal(out, want)
    out = np.empty(7)
    q = np.full(7, np.nan)
    assert not limit_step(q, np.zeros(7), lo, hi, vmax, 1e-3, out)  # as numpy: NaN propagates
    assert np.isnan(out).all()


def _step_limit_numpy(T_from, T_to, max_dp, max_dr):  # the implementation it replaced
    if np.array_equal(T_from, T_to):
        return T_to.copy()
    dp = T_to[:3, 3] - T_from[:3, 3]
    n = math.sqrt(float(dp @ dp))
    out = T_to.copy()
    if n > max_dp:
        out[:3, 3] = T_from[:3, 3] + dp * (max_dp / n)
    R = T_to[:3, :3] @ T_from[:3, :3].T
    if 0.5 * (np.trace(R) - 1.0) < math.cos(max_dr):
        w = pin.log3(R)
        out[:3, :3] = pin.exp3(w * (max_dr / float(np.linalg.norm(w)))) @ T_from[:3, :3]
    return out


def test_se3_step_limit_matches_the_numpy_version():
    rng = np.random.default_rng(4)
    for _ in range(200):
        T_from = pin.SE3.Random().homogeneous
        dT = pin.exp6(rng.normal(0, 1, 6) * rng.choice([1e-4, 1e-2, 1.0])).homogeneous
        T_to = T_from @ dT
        got = _se3_step_limit(T_from, T_to, 5e-5, 2e-3)
        np.testing.assert_allclose(got, _step_limit_numpy(T_from, T_to, 5e-5, 2e-3), atol=1e-15)
        assert (
            np.linalg.norm(got[:3, 3] - T_from[:3, 3]) <= 5e-5 + 1e-15
        )  # rounding of the subtraction
    T = pin.SE3.Random().homogeneous
    out = np.empty((4, 4))
    assert se3_translation_limit(T, T, 1e-3, 0.5, out) == 0 and np.array_equal(out, T)


class _Axes(JointActuators):
    def __init__(self):
        super().__init__("axes", ("a", "b"), [-1.0, -1.0], [1.0, 1.0], [1.0, 2.0], 0.01)

    def now(self):
        return 0.0

    def _command(self, position):
        pass

    def _read(self):
        return JointState(0.0, np.zeros(2), np.zeros(2), np.zeros(2))


@pytest.mark.parametrize(
    ("cmds", "error", "words"),
    [
        ([[0.0, np.nan]], InvalidInput, "must be finite"),
        ([[0.0, 1.5]], NotWithinLimits, "b"),
        ([[0.5, 2.0]], NotWithinLimits, "b"),  # finite checked everywhere, limits name the first
        ([[0.0, 0.0], [0.0, 0.03]], NotWithinLimits, "b velocity"),
        ([[0.0, 0.0], [0.02, 0.0]], NotWithinLimits, "a velocity"),
    ],
)
def test_joint_command_checks_name_the_first_problem(cmds, error, words):
    axes = _Axes()
    for c in cmds[:-1]:
        axes.command(np.array(c))
    with pytest.raises(error, match=words):
        axes.command(np.array(cmds[-1]))


def test_joint_command_within_limits_and_speed_passes():
    axes = _Axes()
    axes.command(np.array([0.0, 0.0]))
    axes.command(np.array([0.01, 0.02]))  # exactly the velocity limit × period
    assert np.array_equal(axes._last_command, [0.01, 0.02])


def test_finite_check_is_numpys():
    from i2snake.model._kernels import all_finite

    rng = np.random.default_rng(5)
    for _ in range(50):
        v = rng.normal(0, 1e3, 7)
        v[rng.integers(7)] = rng.choice([np.nan, np.inf, -np.inf, 1.0])
        assert all_finite(v) == bool(np.all(np.isfinite(v)))
    assert all_finite(np.full(7, 1e308))  # large is finite (a sum of squares would overflow)


def test_debiased_wrench_is_the_numpy_subtraction_bit_for_bit():
    from i2snake.backends._checks import debias_wrench

    rng = np.random.default_rng(6)
    for _ in range(50):
        f, tau, bias = rng.normal(0, 10, 3), rng.normal(0, 1, 3), rng.normal(0, 1, 6)
        out = np.empty(6)
        assert debias_wrench(f, tau, bias, out)
        assert np.array_equal(out, np.concatenate([f, tau]) - bias)
    f[1] = np.nan
    assert not debias_wrench(f, tau, bias, np.empty(6))


def test_pose_check_is_the_numpy_one():
    from i2snake.backends._checks import check_pose

    def numpy_code(T):
        if not np.all(np.isfinite(T)):
            return 1
        R = T[:3, :3]
        return 2 if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 else 0

    rng = np.random.default_rng(7)
    for scale in (0.0, 1e-8, 1e-5, 1e-3):
        for _ in range(30):
            T = pin.SE3.Random().homogeneous
            T[:3, :3] += rng.normal(0, scale, (3, 3))
            assert check_pose(T, 1e-6) == numpy_code(T)
    T[2, 1] = np.nan
    assert check_pose(T, 1e-6) == numpy_code(T) == 1


def test_range_check_is_the_numpy_one():
    from i2snake.runtime._kernels import first_beyond_range

    rng = np.random.default_rng(8)
    fr, tr = np.array([80.0, 80.0, 240.0]), np.array([4.0, 4.0, 4.0])
    for _ in range(100):
        w = np.hstack([rng.normal(0, 40, (9, 3)), rng.normal(0, 1.5, (9, 3))])
        flags = rng.random(8) < 0.05  # for rows 1…8
        over = (np.abs(w[:, :3]) >= fr).any(axis=1) | (np.abs(w[:, 3:]) >= tr).any(axis=1)
        over[1:] |= flags
        for b in (1, 4, 9):
            want = 1 + int(np.argmax(over[1:b])) if over[1:b].any() else -1
            assert first_beyond_range(w, 1, b, flags, fr, tr) == want
    at = np.zeros((1, 6))
    at[0, 0] = -80.0
    assert first_beyond_range(at, 0, 1, np.zeros(1, bool), fr, tr) == 0  # at the range counts
    ok = np.zeros((2, 6))
    assert first_beyond_range(ok, 0, 2, np.array([False, True]), fr, tr) == 1  # a flag counts


def test_handle_wrenches_are_the_matrix_products():
    from i2snake.runtime._kernels import handle_wrenches

    rng = np.random.default_rng(10)
    z3 = np.zeros(3)
    for _ in range(50):
        T_wb, T_bft = pin.SE3.Random().homogeneous, pin.SE3.Random().homogeneous
        w_ft = np.hstack([rng.normal(0, 5, (9, 3)), rng.normal(0, 0.5, (9, 3))])
        w, fb = np.full((9, 6), 7.0), np.full((9, 3), 7.0)
        handle_wrenches(T_wb, T_bft, np.linalg.inv(T_wb), w_ft, 8, z3, z3, w, fb)
        R = (T_wb @ T_bft)[:3, :3]
        np.testing.assert_allclose(w[:8, :3], w_ft[:8, :3] @ R.T, rtol=0, atol=1e-13)
        np.testing.assert_allclose(w[:8, 3:], w_ft[:8, 3:] @ R.T, rtol=0, atol=1e-13)
        np.testing.assert_allclose(fb[:8], w_ft[:8, :3] @ T_bft[:3, :3].T, rtol=0, atol=1e-13)
        assert np.all(w[8] == 7.0) and np.all(fb[8] == 7.0)  # only the first m rows


def test_handle_wrenches_take_out_the_payload_weight_the_sensor_reads():
    from i2snake.calibration.payload import gravity_wrench
    from i2snake.runtime._kernels import handle_wrenches

    rng = np.random.default_rng(11)
    g = np.array([0.0, 0.0, -9.81])
    for _ in range(50):
        T_wb, T_bft = pin.SE3.Random().homogeneous, pin.SE3.Random().homogeneous
        R = (T_wb @ T_bft)[:3, :3]
        mass, com = rng.uniform(0.2, 3.0), rng.normal(0, 0.05, 3)
        hand = np.hstack([rng.normal(0, 5, (4, 3)), rng.normal(0, 0.5, (4, 3))])  # sensor frame
        w_ft = hand + gravity_wrench(R, mass, com, g)  # what the sensor reads: hand + weight
        w, fb = np.empty((4, 6)), np.empty((4, 3))
        handle_wrenches(T_wb, T_bft, np.linalg.inv(T_wb), w_ft, 4, mass * g, com, w, fb)
        # what is left is the hand's wrench alone, in world axes
        np.testing.assert_allclose(w[:, :3], hand[:, :3] @ R.T, rtol=0, atol=1e-12)
        np.testing.assert_allclose(w[:, 3:], hand[:, 3:] @ R.T, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fb, hand[:, :3] @ T_bft[:3, :3].T, rtol=0, atol=1e-12)


def test_held_mean_is_the_mean_of_the_zero_order_hold_over_the_steps():
    from i2snake.runtime._kernels import held_mean

    t = np.r_[0.0, np.arange(1, 9) / 8000, 99.0]  # held, the tick's 8, one row beyond m
    x = np.arange(10.0)[:, None] * np.array([1.0, -1.0, 2.0])
    out = np.empty(3)
    held_mean(t, 9, 1e-3, 50e-6, 20, x, out)
    idx = [0, 0, 1, 1, 2, 2, 2, 3, 3, 4, 4, 4, 5, 5, 6, 6, 6, 7, 7, 8]
    np.testing.assert_allclose(out, x[idx].mean(axis=0), rtol=0, atol=1e-15)
    held_mean(t, 1, 1e-3, 50e-6, 20, x, out)  # the held sample only
    np.testing.assert_array_equal(out, x[0])


def test_clips_are_numpys_bit_for_bit():
    from i2snake.runtime._kernels import append_clipped, clip_rate_range

    rng = np.random.default_rng(11)
    lo, hi, vmax = -np.ones(7), np.ones(7), np.linspace(1.0, 3.0, 7)
    for _ in range(200):
        prev = rng.uniform(-1, 1, 7)
        x = prev + rng.normal(0, 0.05, 7) * rng.choice([0.1, 1.0, 30.0])
        out = np.empty(7)
        clip_rate_range(x, prev, vmax, 0.01, lo, hi, out)
        want = np.clip(np.clip(x, prev - vmax * 0.01, prev + vmax * 0.01), lo, hi)
        assert np.array_equal(out, want)
        g = float(rng.normal(0, 2))
        out = np.empty(7)
        append_clipped(x[:6], g, lo, hi, out)
        assert np.array_equal(out, np.clip(np.append(x[:6], g), lo, hi))
    x[2] = np.nan
    clip_rate_range(x, prev, vmax, 0.01, lo, hi, out)
    assert np.isnan(out[2])


def test_distances_are_numpys_norms():
    from i2snake.runtime._kernels import distance3, world_distance

    rng = np.random.default_rng(12)
    for _ in range(100):
        a, b = rng.normal(0, 1, 3), rng.normal(0, 1, 3)
        assert distance3(a, b) == pytest.approx(float(np.linalg.norm(a - b)), rel=1e-15)
        T = pin.SE3.Random().homogeneous
        want = float(np.linalg.norm((T @ np.append(a, 1.0))[:3] - b))
        assert world_distance(T, a, b) == pytest.approx(want, rel=1e-14)


def test_frame_poses_share_one_forward_kinematics():
    from i2snake.config.platform import load_platform
    from i2snake.model.iiwa import ArmModel

    arm = ArmModel(load_platform())
    rng = np.random.default_rng(13)
    for _ in range(20):
        q = rng.uniform(arm.lower, arm.upper)
        T5, T_sb = arm.frame_poses(q, ("lbr_iiwa_link_5", "snake_base"))
        assert np.array_equal(T5[:3, 3], arm.elbow_position(q))  # the elbow: joint 5's origin
        assert np.array_equal(T_sb, arm.frame_pose(q, "snake_base"))
