"""Registration (Kabsch/Horn), pivot calibration, F/T bias and axis check, homing traces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from i2snake.calibration import ft, homing, registration
from i2snake.calibration.errors import CalibrationDidNotConverge, CalibrationError, NotAtRest
from i2snake.errors import NotWithinLimits


def _rot(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_kabsch_recovers_rotation_translation_and_scale():
    rng = np.random.default_rng(0)
    R, t = _rot(rng), rng.normal(size=3)
    P = rng.normal(size=(20, 3))
    Q = 1.7 * P @ R.T + t
    R2, t2, s = registration.kabsch(P, Q, with_scale=True)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)
    assert s == pytest.approx(1.7)


def test_kabsch_never_returns_a_reflection():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(10, 3))
    Q = P * np.array([1.0, 1.0, -1.0])  # a mirror image: no rotation fits it
    R, _, _ = registration.kabsch(P, Q)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)


def test_point_pair_residuals_in_metres():
    rng = np.random.default_rng(2)
    R, t = _rot(rng), rng.normal(size=3)
    P = rng.uniform(-0.2, 0.2, (30, 3))
    Q = P @ R.T + t + rng.normal(0, 1e-3, (30, 3))
    reg = registration.fit_point_pairs(P, Q)
    assert reg.rms_m == pytest.approx(math.sqrt(3) * 1e-3, rel=0.3)
    assert reg.max_m >= reg.rms_m
    np.testing.assert_allclose(reg.R_monitor_tracker, R, atol=0.02)


def test_axis_motions_bad_strokes_are_named():
    line = np.outer(np.linspace(0, 0.1, 50), [1.0, 0, 0])
    short = np.outer(np.linspace(0, 0.01, 50), [0, 1.0, 0])
    with pytest.raises(CalibrationError, match=r"motion \+y: moved only 10.0 mm"):
        registration.fit_axis_motions({"+x": line, "+y": short})
    curved = np.column_stack(
        [np.zeros(50), np.linspace(0, 0.1, 50), 0.05 * np.sin(np.linspace(0, np.pi, 50))]
    )
    with pytest.raises(CalibrationError, match=r"motion \+y: not straight"):
        registration.fit_axis_motions({"+x": line, "+y": curved})
    with pytest.raises(CalibrationError, match="two different monitor axes"):
        registration.fit_axis_motions({"+x": line, "-x": -line})
    diag = np.outer(np.linspace(0, 0.1, 50), [1.0, 1.0, 0]) / math.sqrt(2)
    with pytest.raises(CalibrationError, match=r"off the monitor axis"):
        registration.fit_axis_motions({"+x": line, "+y": diag})


def test_scale_limits():
    assert registration.check_scale(0.3) == 0.3
    with pytest.raises(NotWithinLimits, match="motion scale"):
        registration.check_scale(2.0, (0.05, 1.0))


def test_pivot_calibration():
    rng = np.random.default_rng(3)
    tip, pivot = np.array([0.0, 0.01, 0.12]), np.array([0.3, -0.1, 0.05])
    Ts = []
    for _ in range(30):
        R = _rot(rng)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, pivot - R @ tip + rng.normal(0, 2e-4, 3)
        Ts.append(T)
    res = registration.pivot_calibration(Ts)
    np.testing.assert_allclose(res.p_tip_in_marker, tip, atol=1e-3)
    np.testing.assert_allclose(res.p_pivot_in_tracker, pivot, atol=1e-3)


def test_ft_bias_and_rest_check():
    rng = np.random.default_rng(4)
    noise = np.array([0.05, 0.05, 0.1, 2e-3, 2e-3, 2e-3])
    bias = np.array([2.0, -1.0, 5.0, 0.1, 0.0, -0.05])
    t = np.arange(1000) * 1e-3
    W = bias + rng.normal(0, noise, (1000, 6))
    res = ft.estimate_bias(t, W)
    assert np.all(np.abs(res.bias - bias) < noise)
    assert np.all(np.abs(res.bias - bias) < 4 * res.bias_std)
    np.testing.assert_allclose(res.noise_std, noise, rtol=0.1)
    held = W.copy()
    held[:, 1] += rng.normal(0, 2.0, 1000)  # a hand on the handle
    with pytest.raises(NotAtRest, match=r"^the handle is not at rest: fy std 1\.9\d N > 0\.5"):
        ft.estimate_bias(t, held)


def test_ft_axis_check_recovers_gain_error_and_crosstalk():
    rng = np.random.default_rng(5)
    S = np.eye(6) + 0.01 * rng.normal(size=(6, 6))
    A = ft.standard_loads()
    M = A @ S.T
    chk = ft.check_axes(A, M)
    np.testing.assert_allclose(chk.sensitivity, S, atol=1e-12)
    np.testing.assert_allclose(chk.gain_error, np.diag(S) - 1, atol=1e-12)
    fs = np.array(ft.MINI40_FULL_SCALE)
    assert chk.crosstalk[3, 0] == pytest.approx(S[3, 0] * fs[0] / fs[3])
    assert chk.crosstalk[2, 2] == 0.0
    with pytest.raises(CalibrationError, match="all six axes"):
        ft.check_axes(A[:4], M[:4])


def test_stall_detection_and_offsets():
    t = np.arange(200) * 0.01
    true = np.minimum(0.5 * t, 0.6)  # hits the stop at t = 1.2 s
    cmd = 0.5 * t
    cur = 2.0 * (cmd - true) + 0.01
    st = homing.detect_stall("m", t, true + 0.1, cur, threshold=0.05, hold=3)
    assert st.position == pytest.approx(0.7)
    assert 1.2 <= st.t <= 1.3
    assert homing.offset_from_stall(st, 0.6) == pytest.approx(0.1)
    with pytest.raises(CalibrationDidNotConverge, match=r"DOF 'm': no hard stop"):
        homing.detect_stall("m", t, true, cur, threshold=5.0)
    idx = (np.abs(cmd - 0.3) < 0.01).astype(int)
    assert homing.offset_from_index("m", cmd + 0.2, idx, 0.3) == pytest.approx(
        0.2 - 0.005, abs=6e-3
    )
    np.testing.assert_allclose(homing.apply_offsets([1.0, 2.0], [0.1, -0.1]), [0.9, 2.1])


def test_collinear_or_coincident_points_are_refused_not_fitted():
    rng = np.random.default_rng(5)
    R, t = _rot(rng), rng.normal(size=3)
    for P in (np.outer(np.linspace(0, 0.2, 6), [1.0, 2.0, 3.0]), np.ones((4, 3))):
        with pytest.raises(CalibrationError, match="collinear or coincident"):
            registration.fit_point_pairs(P, P @ R.T + t)
    P = rng.uniform(-0.1, 0.1, (6, 3))
    P[:, 2] = 0.0  # coplanar points determine the rotation
    reg = registration.fit_point_pairs(P, P @ R.T + t)
    np.testing.assert_allclose(reg.R_monitor_tracker, R, atol=1e-9)


def _about(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def test_pivot_about_nearly_one_axis_is_refused():
    """Turning about one axis leaves the tip undetermined along it: 0.1 mm of noise would
    put the tip tens of centimetres off with a sub-millimetre residual."""
    rng = np.random.default_rng(6)
    tip, pivot = np.array([0.01, -0.02, 0.15]), np.array([0.3, 0.1, -0.2])
    Ts = []
    for a in np.linspace(-0.5, 0.5, 20):
        R = _about([0, 0, 1], a) @ _about([1, 0, 0], 1e-4 * rng.normal())
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, pivot - R @ tip + rng.normal(0, 1e-4, 3)
        Ts.append(T)
    with pytest.raises(CalibrationError, match="do not rotate about two axes"):
        registration.pivot_calibration(Ts)


def test_strokes_may_start_where_the_last_one_ended():
    """A surgeon following the prompts does not return to the start point between motions."""
    rng = np.random.default_rng(7)
    R = _rot(rng)  # tracker → monitor
    s = np.linspace(0.0, 0.08, 40)[:, None]
    here, motions = np.array([0.1, 0.2, 0.3]), {}
    origin = here + rng.normal(0, 1e-4, (20, 3))
    for name in ("+x", "+y", "+z"):
        path = here + s * (R.T @ registration.MONITOR_AXES[name])
        motions[name] = path + rng.normal(0, 1e-4, path.shape)
        here = path[-1]
    reg = registration.fit_axis_motions(motions, origin)
    dR = reg.R_monitor_tracker @ R.T
    assert math.degrees(math.acos(min(1.0, (np.trace(dR) - 1) / 2))) < 0.3
