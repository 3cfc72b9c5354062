"""Deadband/gain model, sweep, fit and the teleop inverse, checked against independent
computations."""

from __future__ import annotations

import numpy as np
import pytest

from i2snake.calibration.deadband import (
    DeadbandCompensator,
    DeadbandDof,
    compensate,
    deadband_output,
    fit_deadband,
    play_operator,
    triangle_sweep,
    triangle_waypoints,
)
from i2snake.calibration.errors import CalibrationDidNotConverge
from i2snake.errors import InvalidInput


def _play_by_cases(u, b):
    """The textbook three-case backlash (research/algorithms.md §2.5), written separately."""
    y = [u[0] - b / 2]
    for k in range(1, len(u)):
        if u[k] - b / 2 > y[-1]:  # pushing up beyond the band
            y.append(u[k] - b / 2)
        elif u[k] + b / 2 < y[-1]:  # pushing down beyond the band
            y.append(u[k] + b / 2)
        else:  # inside the band: output holds
            y.append(y[-1])
    return np.array(y)


def test_play_operator_matches_the_three_case_definition():
    rng = np.random.default_rng(0)
    u = np.cumsum(rng.normal(0, 0.02, 500))
    for b in (0.0, 0.03, 0.2):
        np.testing.assert_allclose(play_operator(u, b), _play_by_cases(u, b), atol=1e-15)
    # and the stateful DOF gives the same outputs
    d = DeadbandDof(0.03, 0.9, 0.01)
    np.testing.assert_allclose(
        [d.output(x) for x in u], deadband_output(u, 0.03, 0.9, 0.01), atol=1e-15
    )


def test_output_holds_inside_the_band_and_follows_outside():
    u = np.array([0.0, 0.1, 0.2, 0.15, 0.11, 0.05, 0.0])
    y = play_operator(u, 0.1)
    # rising: u − b/2; turning down by less than b: held at 0.15; then u + b/2
    np.testing.assert_allclose(y, [-0.05, 0.05, 0.15, 0.15, 0.15, 0.1, 0.05], atol=1e-15)


def test_sweep_is_a_triangle_of_growing_amplitude_within_the_step_limits():
    sw = triangle_sweep(0.2, [0.1, 0.3], 0.02, max_step_per_tick=0.007, dwell=2)
    np.testing.assert_allclose(triangle_waypoints(0.2, [0.1, 0.3])[1:4], [0.3, 0.1, 0.2])
    assert np.abs(np.diff(sw.command)).max() <= 0.007 + 1e-12
    assert sw.command.max() == pytest.approx(0.5) and sw.command.min() == pytest.approx(-0.1)
    assert sw.command[-1] == pytest.approx(0.2)
    # every settled sample ends a stair held for `dwell` commands
    idx = np.flatnonzero(sw.settled)
    assert np.all(sw.command[idx] == sw.command[idx - 1])
    assert np.all(sw.command[idx] == sw.command[idx - 2])
    with pytest.raises(InvalidInput):
        triangle_sweep(0.0, [0.1, -0.2], 0.02, max_step_per_tick=0.01)


def _sweep_data(b, g, c, noise, seed):
    rng = np.random.default_rng(seed)
    sw = triangle_sweep(0.0, [0.2, 0.4, 0.7], 0.03, max_step_per_tick=0.0135, dwell=2)
    theta = deadband_output(sw.command, b, g, c)[sw.settled]
    return sw.command[sw.settled], theta + rng.normal(0, noise, theta.size)


@pytest.mark.parametrize(("b", "g"), [(0.02, 0.9), (0.08, 0.97), (0.15, 1.05)])
def test_fit_recovers_backlash_and_gain(b, g):
    u, th = _sweep_data(b, g, 0.01, 1e-3, seed=int(b * 1000))
    f = fit_deadband("proximal_A", u, th)
    assert f.backlash == pytest.approx(b, rel=0.03)
    assert f.gain == pytest.approx(g, rel=0.003)
    assert f.offset == pytest.approx(0.01, abs=1e-3)
    assert f.rms_residual == pytest.approx(1e-3, rel=0.25)


def test_stated_uncertainties_match_the_scatter_of_repeated_fits():
    fits = [fit_deadband("d", *_sweep_data(0.05, 0.93, 0.0, 2e-3, seed=s)) for s in range(40)]
    b = np.array([f.backlash for f in fits])
    g = np.array([f.gain for f in fits])
    b_std = np.mean([f.backlash_std for f in fits])
    g_std = np.mean([f.gain_std for f in fits])
    assert 0.6 < b.std(ddof=1) / b_std < 1.6
    assert 0.6 < g.std(ddof=1) / g_std < 1.6


def test_no_motion_and_nonsense_are_refused_naming_the_dof():
    u, _ = _sweep_data(0.05, 0.93, 0.0, 1e-3, seed=1)
    rng = np.random.default_rng(2)
    with pytest.raises(CalibrationDidNotConverge, match=r"DOF 'distal_B': no motion measured"):
        fit_deadband("distal_B", u, 0.3 + rng.normal(0, 1e-4, u.size))  # stuck
    with pytest.raises(CalibrationDidNotConverge, match=r"DOF 'roll': no motion measured"):
        fit_deadband("roll", u, np.full(u.size, np.nan))  # sensor sees nothing
    with pytest.raises(CalibrationDidNotConverge, match=r"DOF 'middle_A': the fit did not"):
        fit_deadband("middle_A", u, rng.uniform(-0.5, 0.5, u.size))  # unrelated motion


def _track(x_d, dt, dof, commander):
    out = []
    for x in x_d:
        out.append(dof.output(float(commander(x))))
    return np.array(out)


def test_compensator_more_than_halves_the_tracking_error():
    b, g, c = 0.08, 0.92, 0.01
    # identify from a noisy sweep, as in the procedure
    f = fit_deadband("middle_A", *_sweep_data(b, g, c, 1e-3, seed=9))
    dt = 0.01
    t = np.arange(0, 8.0, dt)
    x_d = 0.3 * np.sin(2 * np.pi * t / 4.0) + 0.1 * np.sin(2 * np.pi * t / 1.3)
    raw = _track(x_d, dt, DeadbandDof(b, g, c), lambda x: x)
    comp = DeadbandCompensator([f.backlash], [f.gain], [f.offset], v0=0.02)
    fixed = _track(x_d, dt, DeadbandDof(b, g, c), lambda x: comp.step(np.array([x]), dt)[0])
    e_raw = np.sqrt(np.mean((raw - x_d)[100:] ** 2))
    e_comp = np.sqrt(np.mean((fixed - x_d)[100:] ** 2))
    print(f"tracking RMS: {e_raw * 1e3:.2f} mrad raw, {e_comp * 1e3:.2f} mrad compensated")
    assert e_comp < 0.25 * e_raw


def test_compensate_formula_and_checks():
    u = compensate(np.array([0.2, -0.1]), np.array([1.0, -1e-9]), [0.1, 0.1], [0.9, 1.0], 0.0, 0.02)
    assert u[0] == pytest.approx(0.2 / 0.9 + 0.05 * np.tanh(50.0))
    assert u[1] == pytest.approx(-0.1 - 0.05 * np.tanh(1e-9 / 0.02))
    with pytest.raises(InvalidInput):
        compensate(0.0, 0.0, 0.1, 0.0)
    with pytest.raises(InvalidInput):
        DeadbandCompensator([0.1], [1.0], v0=0.0)


def test_a_play_or_offset_no_file_may_hold_is_refused_by_the_fit():
    u, th = _sweep_data(0.05, 0.93, 0.0, 1e-3, seed=3)
    with pytest.raises(CalibrationDidNotConverge, match=r"DOF 'roll'.*offset 0\.8"):
        fit_deadband("roll", u, th + 0.8)  # a joint 46° off where the encoder says
