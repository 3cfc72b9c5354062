"""Joint-limit-based Jacobian modification."""

from __future__ import annotations

import numpy as np
import pytest

from i2snake.control import _kernels as K
from i2snake.control.dls import DlsParams, damped_step
from i2snake.control.jlm import JlmParams, jlm_gains, limit_margin


def test_gains_follow_the_documented_formula() -> None:
    lower, upper = np.full(4, -1.0), np.full(4, 1.0)
    q = np.array([0.0, 0.9, 0.9, -0.5])
    dq = np.array([1.0, 1.0, -1.0, -1.0])
    h = jlm_gains(q, dq, lower, upper, JlmParams(power=4.0, h_min=1e-3))
    assert h[0] == 1.0  # mid-range: x = 0 → h = 1 − 0 = 1
    assert h[1] == pytest.approx(1.0 - 0.9**4)  # towards the upper limit
    assert h[2] == 1.0  # moving away from it
    assert h[3] == pytest.approx(1.0 - 0.5**4)
    h = jlm_gains(np.array([1.0]), np.array([1.0]), np.array([-1.0]), np.array([1.0]))
    assert h[0] == pytest.approx(1e-3)  # on the limit: h_min
    masked = jlm_gains(q, dq, lower, upper, mask=np.array([0, 0, 0, 1.0]))
    assert np.array_equal(masked[:3], np.ones(3))


def test_modified_step_still_meets_the_task_and_spares_the_joint_near_its_limit() -> None:
    rng = np.random.default_rng(0)
    J = rng.normal(size=(3, 6))
    e = rng.normal(size=3)
    lower, upper = np.full(6, -1.0), np.full(6, 1.0)
    plain, _ = damped_step(J, e, params=DlsParams(mu0=1e-9))
    j = int(np.argmax(np.abs(plain)))
    q = np.zeros(6)
    q[j] = 0.95 * np.sign(plain[j])  # joint j is near the limit it is moving towards
    h = jlm_gains(q, plain, lower, upper)
    dq, _ = damped_step(J, e, params=DlsParams(mu0=1e-9), weights=h)
    assert np.allclose(J @ dq, e, atol=1e-10)  # J dq = J_m J_m⁺ e = e
    assert abs(dq[j]) < 0.5 * abs(plain[j])


def test_limit_margin() -> None:
    assert limit_margin(
        np.array([0.5, -0.9]), np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    ) == pytest.approx(0.1)


@pytest.mark.parametrize("w0", [1.0, 0.05])
def test_compiled_two_pass_step_equals_the_composition(w0) -> None:
    """Pass 1 with cfg's column weights w (the dual step's insertion_length: w0 on column
    0), pass 2 with w times the JLM gains; the kernel ignored w before."""
    rng = np.random.default_rng(1)
    J = rng.normal(size=(6, 8))
    T_cur, T_des = np.eye(4), np.eye(4)
    T_des[:3, 3] = [0.01, -0.02, 0.005]
    lower, upper = np.full(8, -1.0), np.full(8, 1.0)
    q = rng.uniform(-0.9, 0.9, size=8)
    mask = np.array([0.0] + [1.0] * 7)
    p = DlsParams(mu0=1e-9)
    w = np.array([w0] + [1.0] * 7)
    cfg = np.vstack([lower, upper, np.full(8, np.inf), w])
    e = np.empty(6)
    K.task_error(T_cur, T_des, p.vector(), e)
    for enabled in (False, True):
        out = np.empty(8)
        jlm = JlmParams(enabled=enabled).vector()
        K.jlm_pose_step(J, T_cur, T_des, q, cfg, mask, jlm, p.vector(), out)
        dq, _ = damped_step(J, e, params=p, weights=w)
        if enabled:
            h = jlm_gains(q, dq, lower, upper, mask=mask)
            assert h[0] == 1.0 and np.any(h[1:] < 1.0)
            dq, _ = damped_step(J, e, params=p, weights=h * w)
        assert np.allclose(out - q, dq, atol=1e-13)
        if w0 < 1.0:  # the weighted column moves less than unweighted
            unweighted, _ = damped_step(J, e, params=p)
            assert abs(dq[0]) < 0.5 * abs(unweighted[0])


def test_a_weighted_joint_stopped_on_its_limit_leaves_the_task_to_the_others() -> None:
    """With a column weight (3 on joint 0), a step that would take the weighted joint past its
    limit stops it on the limit and solves the rest of the task with the other joints (the
    plain least norm over them, computed here by numpy's pseudo-inverse); a velocity limit
    scales the weighted step as a whole."""
    rng = np.random.default_rng(3)
    J = rng.normal(size=(6, 8))
    q = np.zeros(8)
    q[0] = 0.99
    lower, upper = np.full(8, -1.0), np.full(8, 1.0)
    w = np.array([3.0] + [1.0] * 7)
    p = DlsParams(mu0=1e-9, error="pose")
    T_cur, T_des = np.eye(4), np.eye(4)
    T_des[:3, 3] = J[:3, 0] * 0.05  # mostly joint 0's own motion, 5× its room
    e = np.empty(6)
    K.task_error(T_cur, T_des, p.vector(), e)
    free, _ = damped_step(J, e, params=p, weights=w)
    assert free[0] > 0.01  # unlimited, it would leave its range
    mask, jlm = np.zeros(8), JlmParams(enabled=False).vector()
    out = np.empty(8)
    cfg = np.vstack([lower, upper, np.full(8, np.inf), w])
    K.jlm_pose_step(J, T_cur, T_des, q, cfg, mask, jlm, p.vector(), out)
    assert out[0] == 1.0
    rest = np.linalg.pinv(J[:, 1:]) @ (e - J[:, 0] * (1.0 - q[0]))
    np.testing.assert_allclose(out[1:] - q[1:], rest, atol=1e-12)
    # a velocity limit: the weighted direction, scaled as a whole to the tightest joint
    q = np.zeros(8)
    dq_max = np.full(8, 0.5 * np.abs(free).max())
    cfg = np.vstack([lower, upper, dq_max, w])
    K.jlm_pose_step(J, T_cur, T_des, q, cfg, mask, jlm, p.vector(), out)
    np.testing.assert_allclose(out, 0.5 * free, atol=1e-13)


def test_a_joint_without_range_is_left_unmodified() -> None:
    """lower == upper divided by zero inside the compiled kernel; now the gain is 1."""
    h = jlm_gains(
        np.array([0.2, 0.5]),
        np.array([1.0, 1.0]),
        np.array([0.2, -1.0]),
        np.array([0.2, 1.0]),
        JlmParams(power=4.0, h_min=0.001),
    )
    assert h[0] == 1.0 and h[1] == pytest.approx(1.0 - 0.5**4)
