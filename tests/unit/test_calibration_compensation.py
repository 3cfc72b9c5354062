"""``load_motor_compensation``: a calibration file → the runtime's motor-command hook."""

from __future__ import annotations

import numpy as np
import pytest

from i2snake.calibration.compensation import load_motor_compensation
from i2snake.calibration.deadband import DeadbandDof
from i2snake.calibration.errors import CalibrationError, DeviceMismatch
from i2snake.calibration.files import (
    Calibration,
    DofEntry,
    FTSection,
    TendonSection,
    save_calibration,
)
from i2snake.errors import ConfigError
from i2snake.model.snake import ACTUATED

K = np.array([2.0] + [1.8] * 6)  # capstan ratios φ = k·q (the shipped platform's)
B = np.array([0.025] + [0.0417] * 6)  # play [rad of section angle]
G = np.array([0.99, 0.98, 0.97, 0.995, 0.99, 0.985, 1.0])
C = np.array([0.0, 0.003, -0.001, 0.002, 0.0, -0.004, 0.001])
V0 = 0.02


class DiagonalMap:
    def motors_from_sections(self, q):
        return np.asarray(q, float) * K

    def sections_from_motors(self, phi):
        return np.asarray(phi, float) / K


def _write(path, devices=None, tendons=True):
    dofs = [
        DofEntry(name=n, backlash_rad=float(b), gain=float(g), offset_rad=float(c))
        for n, b, g, c in zip(ACTUATED, B, G, C, strict=True)
    ]
    sec = TendonSection(date="2026-12-13", smoothing_velocity=V0, dofs=dofs) if tendons else None
    ft = None if tendons else FTSection(date="2026-12-13", bias=(0.0,) * 6)
    devs = devices or {"snake": "sim snake motors", "force_sensor": "sim F/T sensor"}
    save_calibration(path, Calibration(date="2026-12-13", devices=devs, tendons=sec, ft=ft))
    return path


def test_no_file_no_compensation():
    assert load_motor_compensation("", {"snake": "x"}, DiagonalMap()) is None
    assert load_motor_compensation(None, {"snake": "x"}, DiagonalMap()) is None


def test_refuses_a_file_of_other_devices_in_one_line(tmp_path):
    p = _write(tmp_path / "c.yaml")
    with pytest.raises(DeviceMismatch) as e:
        load_motor_compensation(p, {"snake": "real snake SN42"}, DiagonalMap())
    msg = str(e.value)
    assert "\n" not in msg and "real snake SN42" in msg and "i2snake calibrate tendons" in msg


def test_file_without_tendons_is_refused(tmp_path):
    p = _write(tmp_path / "c.yaml", tendons=False)
    with pytest.raises(CalibrationError, match="no 'tendons' section"):
        load_motor_compensation(p, {"snake": "sim snake motors"}, DiagonalMap())


def test_matches_the_inverse_in_motor_units(tmp_path):
    """For φ = k·q the hook is the inverse deadband with b_φ = k·b, c_φ = k·c, v₀,φ = k·v₀."""
    f = load_motor_compensation(
        _write(tmp_path / "c.yaml"), {"snake": "sim snake motors"}, DiagonalMap()
    )
    dt = 0.01
    rng = np.random.default_rng(3)
    phi0 = rng.uniform(-1, 1, 7)
    phi1 = phi0 + rng.uniform(-0.01, 0.01, 7)
    f(phi0, dt)
    got = f(phi1, dt)
    phidot = (phi1 - phi0) / dt
    expected = (phi1 - K * C) / G + 0.5 * (K * B) * np.tanh(phidot / (K * V0))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_compensated_commands_track_through_the_deadband(tmp_path):
    """A play-operator plant in motor units (play k·b, joint θ = g·p/k + c) driven by the
    nominal command φ = k·q_d lags by ≈ b/2; through the hook it follows q_d."""
    f = load_motor_compensation(
        _write(tmp_path / "c.yaml"), {"snake": "sim snake motors"}, DiagonalMap()
    )
    dt = 0.01
    t = np.arange(0.0, 6.0, dt)
    q_d = 0.3 * np.sin(1.3 * t)[:, None] * np.ones(7)
    plain = [DeadbandDof(k * b, 1.0, 0.0) for k, b in zip(K, B, strict=True)]
    comp = [DeadbandDof(k * b, 1.0, 0.0) for k, b in zip(K, B, strict=True)]
    e_plain, e_comp = [], []
    for qd in q_d:
        phi = K * qd
        th_p = np.array([G[i] * d.output(phi[i]) / K[i] + C[i] for i, d in enumerate(plain)])
        u = f(phi, dt)
        th_c = np.array([G[i] * d.output(u[i]) / K[i] + C[i] for i, d in enumerate(comp)])
        e_plain.append(np.abs(th_p - qd))
        e_comp.append(np.abs(th_c - qd))
    late = t > 1.0  # after the first reversal
    ep, ec = np.array(e_plain)[late], np.array(e_comp)[late]
    assert np.all(ep.max(axis=0) > 0.4 * B)  # the plant really has the play
    assert np.all(ec.mean(axis=0) < 0.2 * ep.mean(axis=0))


def test_scenario_calibration_path_must_exist(tmp_path):
    from i2snake.teleop.config import load_scenario

    (tmp_path / "m.csv").write_text("t,x,y,z,qx,qy,qz,qw,grip,pedal\n0,0,0,0,0,0,0,1,0,none\n")
    sc = tmp_path / "s.yaml"
    sc.write_text("scenario: {name: s, master: m.csv, duration: 1.0, calibration: missing.yaml}\n")
    with pytest.raises(ConfigError, match=r"scenario\.calibration"):
        load_scenario(sc)
    _write(tmp_path / "missing.yaml")
    assert load_scenario(sc).path_of(load_scenario(sc).calibration).is_file()
