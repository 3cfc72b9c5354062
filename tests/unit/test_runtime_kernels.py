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
