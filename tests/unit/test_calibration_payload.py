"""The payload on the F/T sensor: its weight in the sensor frame, and its identification."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from i2snake.calibration.errors import CalibrationError
from i2snake.calibration.payload import fit_payload, gravity_wrench

G = np.array([0.0, 0.0, -9.81])


def test_the_weight_is_mass_times_gravity_at_the_centre_of_mass():
    # sensor z down (hanging): 2 kg at 0.1 m along z pulls along the sensor's +z with
    # 19.62 N and no torque; at 0.1 m along x, τ = c × F = (0, −0.1·19.62, 0)
    R = np.diag([1.0, -1.0, -1.0])  # sensor frame → world: z points down
    w = gravity_wrench(R, 2.0, (0.0, 0.0, 0.1), G)
    np.testing.assert_allclose(w, [0, 0, 19.62, 0, 0, 0], atol=1e-12)
    w = gravity_wrench(R, 2.0, (0.1, 0.0, 0.0), G)
    np.testing.assert_allclose(w, [0, 0, 19.62, 0, -1.962, 0], atol=1e-12)


def _readings(rng, K, mass, com, bias, noise=0.0, spread=1.0):
    Rs = [pin.exp3(rng.normal(0, spread, 3)) for _ in range(K)]
    W = np.array([gravity_wrench(R, mass, com, G) + bias for R in Rs])
    W += noise * np.hstack([np.ones(3), 0.01 * np.ones(3)]) * rng.normal(0, 1, W.shape)
    return Rs, W


def test_the_fit_recovers_mass_centre_of_mass_and_bias():
    rng = np.random.default_rng(1)
    mass, com = 1.37, np.array([0.004, -0.003, 0.091])
    bias = np.array([0.8, -0.5, 1.6, 0.012, -0.02, 0.007])
    Rs, W = _readings(rng, 8, mass, com, bias)
    fit = fit_payload(Rs, W, G)
    assert fit.mass == pytest.approx(mass, abs=1e-12)
    np.testing.assert_allclose(fit.com, com, atol=1e-12)
    np.testing.assert_allclose(fit.bias, bias, atol=1e-12)
    assert fit.rms_residual[0] < 1e-12 and fit.poses == 8


def test_with_noise_the_errors_are_within_the_reported_uncertainty():
    rng = np.random.default_rng(2)
    mass, com = 1.2, np.array([0.01, 0.0, 0.07])
    bias = np.array([0.3, 0.1, -0.2, 0.001, 0.002, -0.003])
    errs = []
    for _ in range(40):
        Rs, W = _readings(rng, 10, mass, com, bias, noise=0.02)
        fit = fit_payload(Rs, W, G)
        errs.append((fit.mass - mass) / fit.mass_std)
        assert fit.rms_residual[0] == pytest.approx(0.02, rel=0.5)
    z = np.array(errs)
    assert abs(z.mean()) < 0.6 and 0.5 < z.std() < 1.6  # standardised errors: ≈ N(0, 1)


def test_an_empty_sensor_is_no_mass_never_a_negative_one():
    """Nothing hangs on the sensor: the unconstrained fit lands on either side of 0 within
    its noise (−9e-5 ± 1.5e-4 kg on the shipped scene, which the calibration file refused);
    held to what a mass can be, it is 0 and the bias the mean reading."""
    rng = np.random.default_rng(3)
    bias = np.array([0.3, -0.2, 0.5, 0.01, 0.0, -0.02])
    for _ in range(30):
        Rs, W = _readings(rng, 7, 0.0, (0.0, 0.0, 0.0), bias, noise=0.01)
        fit = fit_payload(Rs, W, G)
        # either side of zero within its noise: no mass and no centre of mass (a positive
        # fit's m·c/m, two noises, put the centre of mass metres away: the file refused it)
        assert fit.mass == 0.0 and fit.mass_std > 0.0
        np.testing.assert_allclose(fit.bias, W.mean(axis=0), atol=1e-15)
        np.testing.assert_array_equal(fit.com, np.zeros(3))
        np.testing.assert_array_equal(fit.com_std, np.zeros(3))
        np.testing.assert_allclose(fit.bias, bias, atol=0.02)
    # a light payload well above the noise is still a payload
    Rs, W = _readings(rng, 7, 0.01, (0.0, 0.0, 0.05), bias, noise=0.001)
    fit = fit_payload(Rs, W, G)
    assert fit.mass == pytest.approx(0.01, abs=5 * fit.mass_std) and fit.mass > 0


def test_a_weight_that_turns_against_the_poses_is_a_wrong_frame_not_a_mass():
    """Readings whose weight turns the opposite way to the poses (gravity or the sensor's z
    of the wrong sign) fit −1.2 kg far outside the noise: an error that says so, not 0."""
    rng = np.random.default_rng(4)
    Rs, W = _readings(rng, 7, -1.2, (0.0, 0.0, 0.07), np.zeros(6), noise=0.01)
    with pytest.raises(CalibrationError, match=r"negative mass, -1\.2.*mount\.ft_sensor"):
        fit_payload(Rs, W, G)


def test_two_directions_or_too_few_poses_are_refused():
    rng = np.random.default_rng(3)
    Rs, W = _readings(rng, 2, 1.0, (0, 0, 0.1), np.zeros(6))
    with pytest.raises(CalibrationError, match="3 or more orientations"):
        fit_payload(Rs, W, G)
    # four poses, but gravity in only two directions (turns about it do not count)
    R1, R2 = pin.exp3(np.array([0.5, 0, 0])), pin.exp3(np.array([0, 0.6, 0]))
    Rz = [pin.exp3(np.array([0, 0, a])) for a in (0.0, 1.0)]
    Rs = [Rz[0] @ R1, Rz[1] @ R1, Rz[0] @ R2, Rz[1] @ R2]
    W = np.array([gravity_wrench(R, 1.0, (0, 0, 0.1), G) for R in Rs])
    with pytest.raises(CalibrationError, match="three or more different directions"):
        fit_payload(Rs, W, G)
    # three directions within 10°
    Rs = [pin.exp3(np.array([a, 0.0, 0.0])) for a in (0.0, 0.05, 0.1)]
    W = np.array([gravity_wrench(R, 1.0, (0, 0, 0.1), G) for R in Rs])
    with pytest.raises(CalibrationError, match=r"5\.7° at most"):
        fit_payload(Rs, W, G)


def test_bad_arrays_are_refused():
    R = [np.eye(3)] * 3
    with pytest.raises(Exception, match="K×6"):
        fit_payload(R, np.zeros((3, 5)), G)
    W = np.zeros((3, 6))
    W[1, 2] = math.nan
    with pytest.raises(Exception, match="finite"):
        fit_payload(R, W, G)
