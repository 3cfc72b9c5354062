"""Instrument IK (tip position + pointing axis): Jacobian, convergence, limits, robustness."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from i2snake.control import InstrumentIK, InstrumentIKParams, grasper_command
from i2snake.control.instrument_ik import pointing_error
from i2snake.errors import InvalidInput
from i2snake.model.instrument import InstrumentModel


@pytest.fixture(scope="module")
def im(platform) -> InstrumentModel:
    return InstrumentModel(platform.instrument, "instrument_left_")


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two vectors, accurate near 0 and π."""
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b))


def _rotated(z: np.ndarray, angle: float, rng) -> np.ndarray:
    """``z`` turned by ``angle`` about a random axis ⟂ z."""
    k = np.cross(z, rng.normal(size=3))
    return pin.exp3(angle * k / np.linalg.norm(k)) @ z


def _targets(im, rng, n):
    for _ in range(n):
        q_true = rng.uniform(im.lower, im.upper)
        d = rng.uniform(0.0, im.cfg.max_deployed_length)
        T = im.tip_pose(q_true, d)
        yield q_true, d, T[:3, 3], T[:3, 2]


def test_task_jacobian_matches_finite_differences(im):
    ik = InstrumentIK(im)
    rng = np.random.default_rng(11)
    h = 1e-6
    cases = []
    for _q_true, d, p, z in _targets(im, rng, 12):
        q = rng.uniform(im.lower, im.upper)
        cases.append((q, d, p, z))  # far pointing targets
        z_q = im.tip_pose(q, d)[:3, 2]
        for angle in (0.0, 1e-7, 3e-5, 0.4, 2.5):  # aligned, series branch, general, near-π
            cases.append((q, d, p, _rotated(z_q, angle, rng)))
    for q, d, p, z in cases:
        J = ik.task_jacobian(q, z, d)
        fd = np.empty((5, 5))
        for i in range(5):
            dq = h * np.eye(5)[i]
            fd[:, i] = -(ik.task_error(q + dq, p, z, d) - ik.task_error(q - dq, p, z, d)) / (2 * h)
        assert np.abs(J - fd).max() < 1e-7 * max(1.0, np.abs(J).max()), (q, z)


def test_pointing_error_is_the_smallest_rotation_in_the_tip_frame(im):
    rng = np.random.default_rng(12)
    for q in rng.uniform(im.lower, im.upper, size=(30, 5)):
        R = im.tip_pose(q)[:3, :3]
        z_des = _rotated(R[:, 2], rng.uniform(0.0, 3.0), rng)
        e = pointing_error(R, z_des)
        # its norm is the angle between the axes; turning the tip about R·(e, 0) by that angle
        # (an independent Rodrigues rotation) lands its z on the target
        assert abs(np.linalg.norm(e) - _angle(R[:, 2], z_des)) < 1e-12
        w_exit = R @ np.array([e[0], e[1], 0.0])
        assert np.abs(pin.exp3(w_exit) @ R[:, 2] - z_des).max() < 1e-12
    # reversed axis: defined (π about the tip's x), finite Jacobian
    q = np.zeros(5)
    ik = InstrumentIK(im)
    assert np.allclose(pointing_error(np.eye(3), [0, 0, -1.0]), [np.pi, 0.0])
    assert np.all(np.isfinite(ik.task_jacobian(q, [0, 0, -1.0])))


def test_roll_about_the_pointing_axis_is_free(im):
    ik = InstrumentIK(im)
    rng = np.random.default_rng(13)
    for q_true, d, p, z in _targets(im, rng, 20):
        T = im.tip_pose(q_true, d)
        for roll in rng.uniform(-np.pi, np.pi, size=3):
            T_rolled = T @ np.block(
                [[pin.exp3(np.array([0.0, 0.0, roll])), np.zeros((3, 1))], [0, 0, 0, 1]]
            )
            # a target that differs only by a roll about the axis: zero task error
            e = ik.task_error(q_true, T_rolled[:3, 3], T_rolled[:3, 2], d)
            assert np.abs(e).max() < 1e-14
            # and, from anywhere, the step towards the rolled target is the step towards T
            q0 = rng.uniform(im.lower, im.upper)
            a = ik.step(q0, T_rolled[:3, 3], T_rolled[:3, 2], d)
            assert np.abs(a - ik.step(q0, p, z, d)).max() < 1e-12


def test_solve_reaches_fk_targets(im):
    ik = InstrumentIK(im)
    rng = np.random.default_rng(14)
    iterations = []
    for q_true, d, p, z in _targets(im, rng, 40):
        q0 = np.clip(q_true + rng.uniform(-0.2, 0.2, 5), im.lower, im.upper)
        r = ik.solve(q0, p, z, d, tol_m=1e-9, tol_rad=1e-9)
        assert r.converged, (q_true, r)
        # checked independently on the forward kinematics
        T = im.tip_pose(r.q, d)
        assert np.linalg.norm(T[:3, 3] - p) <= 1e-9
        assert _angle(T[:3, 2], z) <= 1e-9
        assert np.all(r.q >= im.lower) and np.all(r.q <= im.upper)
        iterations.append(r.iterations)
    assert max(iterations) <= 15  # measured 9


def test_solve_from_the_straight_singular_instrument(im):
    """q = 0 is singular (no motion along the axis); most targets are still reached from it."""
    ik = InstrumentIK(im)
    rng = np.random.default_rng(15)
    reached = 0
    for _q, d, p, z in _targets(im, rng, 40):
        r = ik.solve(np.zeros(5), p, z, d, tol_m=1e-9, tol_rad=1e-9)
        reached += r.converged
        assert np.all(np.isfinite(r.q))
        assert np.all(r.q >= im.lower) and np.all(r.q <= im.upper)
    assert reached >= 36


def test_each_step_respects_position_and_velocity_limits(im):
    dt = 1e-3
    ik = InstrumentIK(im, dt=dt)
    rng = np.random.default_rng(16)
    dq_max = im.velocity_limit * dt
    for _ in range(20):
        q = rng.uniform(im.lower, im.upper)
        q[rng.integers(0, 5, size=2)] = im.upper[0]  # some hinges start on a limit
        p = rng.uniform(-0.05, 0.05, size=3)  # mostly unreachable
        z = rng.normal(size=3)
        for _ in range(100):
            q_new = ik.step(q, p, z)
            assert np.all(q_new >= im.lower) and np.all(q_new <= im.upper)
            assert np.all(np.abs(q_new - q) <= dq_max * (1 + 1e-12))
            q = q_new
    # an explicit per-step bound overrides dt
    q = np.zeros(5)
    q_new = ik.step(q, [0.01, 0.01, 0.02], [1.0, 0, 1.0], dq_max=np.full(5, 1e-4))
    assert 0 < np.abs(q_new - q).max() <= 1e-4 * (1 + 1e-12)


@pytest.mark.parametrize(
    ("p", "z"),
    [
        ([0.0, 0.0, 0.5], [0, 0, 1.0]),  # straight ahead, out of reach: along the singular axis
        ([1.0, -2.0, 3.0], [0, 1.0, 0]),  # far away
        ([0.0, 0.0, 0.036], [0, 0, -1.0]),  # on the tip, axis reversed (antipode)
        ([0.0, 0.0, 0.036], [1e-12, 0, -1.0]),  # axis almost reversed
        ([0.0, 0.0, 0.036], [0, 0, 1.0]),  # exactly the straight tip: no motion
        ([0.0, 0.0, 0.0], [1.0, 0, 0]),  # inside the channel
    ],
)
def test_unreachable_and_singular_targets_give_bounded_finite_steps(im, p, z):
    p, z = np.array(p), np.array(z)
    free = InstrumentIK(im)  # no velocity limit: only the damping bounds the step
    q0 = np.zeros(5)  # straight: singular
    dq = free.step(q0, p, z) - q0
    assert np.all(np.isfinite(dq))
    assert np.all(np.abs(dq) <= im.upper - im.lower)
    ik = InstrumentIK(im, dt=1e-3)
    q = q0
    e0 = np.linalg.norm(ik._scale * ik.task_error(q, p, z))
    for _ in range(300):
        q_new = ik.step(q, p, z)
        assert np.all(np.isfinite(q_new))
        assert np.all(np.abs(q_new - q) <= im.velocity_limit * 1e-3 * (1 + 1e-12))
        assert np.all(q_new >= im.lower) and np.all(q_new <= im.upper)
        q = q_new
    assert np.linalg.norm(ik._scale * ik.task_error(q, p, z)) <= e0 + 1e-12
    if np.allclose(p, [0, 0, 0.036]) and z[2] > 0:
        assert np.array_equal(q, q0)  # on target at the singularity: nothing moves
    r = free.solve(q0, p, z, max_iterations=50)
    assert np.all(np.isfinite(r.q)) and np.isfinite(r.position_error_m)


def test_tracking_a_moving_target_at_1khz(im):
    """A smooth target path (FK of a smooth joint path) followed within the velocity limits."""
    dt = 1e-3
    ik = InstrumentIK(im, dt=dt)
    t = np.arange(0.0, 1.0, dt)
    amp = np.array([0.5, 0.4, 0.3, 0.4, 0.5])
    q = np.zeros(5)
    worst_m = worst_rad = 0.0
    for k, tk in enumerate(t):
        T = im.tip_pose(amp * np.sin(2 * np.pi * 0.5 * tk + np.arange(5)))
        q = ik.step(q, T[:3, 3], T[:3, 2])
        if k >= 500:  # after the initial catch-up
            T_now = im.tip_pose(q)
            worst_m = max(worst_m, float(np.linalg.norm(T_now[:3, 3] - T[:3, 3])))
            worst_rad = max(worst_rad, _angle(T_now[:3, 2], T[:3, 2]))
    assert worst_m < 1e-6 and worst_rad < 1e-5  # measured 2.1e-8 m, 1.7e-7 rad


def test_length_scale_and_params(im):
    ik = InstrumentIK(im)
    cfg = im.cfg
    assert ik.length_scale == pytest.approx(cfg.hinges * cfg.hinge_spacing + cfg.jaw_length)
    assert InstrumentIK(im, InstrumentIKParams(length_scale=0.01)).length_scale == 0.01
    # the default length scale is the first hinge to tip distance of the straight instrument
    T = im.tip_pose(np.zeros(5), 0.0)
    assert T[2, 3] == pytest.approx(ik.length_scale)
    # a half gain corrects half the (well-conditioned) error in one step
    half = InstrumentIK(im, InstrumentIKParams(gain=0.5))
    q = np.array([0.2, -0.3, 0.25, 0.1, -0.2])
    T = im.tip_pose(q + 1e-6)
    e0 = half.task_error(q, T[:3, 3], T[:3, 2])
    e1 = half.task_error(half.step(q, T[:3, 3], T[:3, 2]), T[:3, 3], T[:3, 2])
    assert np.abs(e1 - 0.5 * e0).max() < 1e-3 * np.abs(e0).max()


def test_bad_input_is_one_line_error(im):
    ik = InstrumentIK(im)
    good = (np.zeros(5), [0, 0, 0.03], [0, 0, 1.0])
    for q, p, z in [
        ([np.nan, 0, 0, 0, 0], good[1], good[2]),
        (np.zeros(4), good[1], good[2]),
        (good[0], [0, np.inf, 0], good[2]),
        (good[0], good[1], [0, 0, 0]),
        (good[0], good[1], [0, 0]),
    ]:
        with pytest.raises(InvalidInput) as err:
            ik.step(q, p, z)
        assert "\n" not in str(err.value)
    with pytest.raises(InvalidInput):
        InstrumentIK(im, dt=-1.0)
    with pytest.raises(InvalidInput):
        ik.step(*good, dq_max=np.full(5, -1.0))


def test_grasper_command(platform):
    lo, hi = platform.instrument.grasper_limits
    assert grasper_command(0.3, (lo, hi)) == 0.3
    assert grasper_command(0.3, (lo, hi), gain=2.0) == pytest.approx(0.6)
    assert grasper_command(-0.2, (lo, hi)) == lo
    assert grasper_command(5.0, (lo, hi)) == hi
    rng = np.random.default_rng(17)
    for grip, gain in zip(rng.uniform(-2, 3, 50), rng.uniform(0.1, 3, 50), strict=True):
        out = grasper_command(grip, (lo, hi), gain)
        assert lo <= out <= hi
        assert out == pytest.approx(min(max(gain * grip, lo), hi))
    for bad in [(np.nan, (lo, hi), 1.0), (0.1, (hi, lo), 1.0), (0.1, (lo, hi), np.inf)]:
        with pytest.raises(InvalidInput):
            grasper_command(*bad)


def test_closed_form_straight_jacobian(im):
    """At q = 0 the pointing rows are ω_x, ω_y of the tip and the axial row is zero."""
    ik = InstrumentIK(im)
    J = ik.task_jacobian(np.zeros(5), [0, 0, 1.0], 0.0)
    h, L = im.cfg.hinge_spacing, ik.length_scale
    lever = L - h * np.arange(5)  # hinge i to the tip
    x_hinge = np.array([1, 0, 1, 0, 1.0])
    assert np.allclose(J[0], (1 - x_hinge) * lever)  # y-hinges move the tip along +x
    assert np.allclose(J[1], -x_hinge * lever)  # x-hinges along −y
    assert np.allclose(J[2], 0.0)
    assert np.allclose(J[3], x_hinge) and np.allclose(J[4], 1 - x_hinge)
