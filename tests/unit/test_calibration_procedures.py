"""The calibration procedures against in-memory devices whose truth the procedures never see."""

from __future__ import annotations

import math

import numpy as np
import pytest

from i2snake.backends.base import JointActuators, JointState, Wrench
from i2snake.calibration import procedures as proc
from i2snake.calibration.errors import CalibrationDidNotConverge, CalibrationError, NotAtRest
from i2snake.calibration.fakes import (
    Clock,
    FakeFT,
    FakeMaster,
    FakeStopMotors,
    FakeTipSensor,
    FakeTransmission,
)
from i2snake.calibration.files import update_calibration
from i2snake.calibration.ft import standard_loads
from i2snake.calibration.procedures import TendonSweepConfig
from i2snake.model.snake import ACTUATED

BACKLASH = np.array([0.04, 0.06, 0.05, 0.08, 0.03, 0.07, 0.05])
GAIN = np.array([0.97, 0.92, 0.95, 0.90, 0.93, 0.96, 0.94])
OFFSET = np.array([0.01, -0.005, 0.0, 0.008, -0.01, 0.0, 0.004])


class NoTruth:
    """Wraps a fake and refuses any ``ground_truth_*`` access by the procedure."""

    def __init__(self, inner):
        object.__setattr__(self, "_inner", inner)

    def __getattr__(self, name):
        if name.startswith("ground_truth"):
            raise AssertionError(f"the procedure read {name}")
        return getattr(self._inner, name)


def _tendon_rig(seed, *, mode="q", snake=None, stuck=(), blind=False, noise=1e-3, lag=0.0):
    rng = np.random.default_rng(seed)
    clock = Clock()
    trans = FakeTransmission(clock, BACKLASH, GAIN, OFFSET, stuck=stuck, lag=lag)
    sensor = FakeTipSensor(trans, rng, mode=mode, noise=noise, snake=snake, blind=blind)
    return trans, sensor


def _check_recovery(result, trans):
    errs = []
    for i, name in enumerate(ACTUATED):
        f = result.fit(name)
        b_err = abs(f.backlash - trans.ground_truth_backlash[i]) / trans.ground_truth_backlash[i]
        g_err = abs(f.gain - trans.ground_truth_gain[i]) / trans.ground_truth_gain[i]
        errs.append((name, b_err, g_err))
        assert b_err < 0.10, (name, f.backlash, trans.ground_truth_backlash[i])
        assert g_err < 0.02, (name, f.gain, trans.ground_truth_gain[i])
        # the stated uncertainty is honest: the error is within a few standard deviations
        assert abs(f.gain - trans.ground_truth_gain[i]) < 6 * f.gain_std + 1e-3
    return errs


def test_tendons_recovered_from_joint_angle_measurements():
    trans, sensor = _tendon_rig(1)
    result = proc.calibrate_tendons(NoTruth(trans), sensor, trans.step)
    assert [f.name for f in result.fits] == list(ACTUATED)
    errs = _check_recovery(result, trans)
    print("max backlash error", max(e[1] for e in errs), "max gain error", max(e[2] for e in errs))


def test_joint_lag_needs_the_dwell():
    # a joint lagging 20 ms behind its transmission (~ a PD-controlled sim joint): the default
    # dwell of 5 periods lets it settle; without dwell the lag reads as extra backlash
    trans, sensor = _tendon_rig(6, lag=0.02)
    _check_recovery(proc.calibrate_tendons(trans, sensor, trans.step), trans)
    trans, sensor = _tendon_rig(6, lag=0.02)
    fast = proc.calibrate_tendons(trans, sensor, trans.step, config=TendonSweepConfig(dwell=0))
    assert fast.fit("middle_B").backlash > 1.2 * trans.ground_truth_backlash[4]


def test_same_seed_same_numbers():
    runs = []
    for _ in range(2):
        trans, sensor = _tendon_rig(9)
        runs.append(proc.calibrate_tendons(trans, sensor, trans.step, dofs=["roll"]).fits[0])
    assert runs[0].backlash == runs[1].backlash and runs[0].gain == runs[1].gain


def test_tendons_recovered_from_noisy_tip_poses(snake):
    # 0.3 mm / 1.5 mrad tip pose noise; the held DOFs sit somewhere inside their own deadband
    trans, sensor = _tendon_rig(2, mode="pose", snake=snake, noise=3e-4)
    cfg = TendonSweepConfig(step=0.05, dwell=1)
    result = proc.calibrate_tendons(NoTruth(trans), sensor, trans.step, snake=snake, config=cfg)
    _check_recovery(result, trans)


def test_sweep_respects_limits_and_progress_reports_every_command():
    trans, sensor = _tendon_rig(3)
    calls = []
    proc.calibrate_tendons(
        trans,
        sensor,
        trans.step,
        dofs=["middle_A"],
        progress=lambda d, t, n: calls.append((d, t, n)),
    )
    assert calls[-1][0] == calls[-1][1] and {c[2] for c in calls} == {"middle_A"}
    assert [c[0] for c in calls] == list(range(1, len(calls) + 1))


def _existing_file(tmp_path, trans):
    path = tmp_path / "calib.yaml"
    trans2, sensor2 = _tendon_rig(4)
    res = proc.calibrate_tendons(trans2, sensor2, trans2.step, dofs=["roll"])
    date = "2026-01-01T00:00:00Z"
    update_calibration(
        path,
        proc.calibration_update(date, proc.device_ids(snake=trans), tendons=res.section(date)),
    )
    return path, path.read_bytes()


@pytest.mark.parametrize(
    ("kwargs", "dof", "words"),
    [
        ({"stuck": ("middle_B",)}, "middle_B", "no motion measured"),
        ({"blind": True}, "roll", "no motion measured"),
    ],
)
def test_stuck_or_unseen_dof_stops_naming_it_and_leaves_the_file(tmp_path, kwargs, dof, words):
    trans, sensor = _tendon_rig(5, **kwargs)
    path, before = _existing_file(tmp_path, trans)
    with pytest.raises(CalibrationDidNotConverge) as exc:
        res = proc.calibrate_tendons(trans, sensor, trans.step)
        update_calibration(
            path, proc.calibration_update("x", {"snake": trans.name}, tendons=res.section("x"))
        )
    msg = str(exc.value)
    assert exc.value.dof == dof and f"DOF {dof!r}" in msg and words in msg
    assert "\n" not in msg
    assert path.read_bytes() == before
    # the snake was brought back to the sweep centre (straight), not left mid-sweep
    np.testing.assert_allclose(trans.read().position, 0.0, atol=1e-12)


def test_ft_bias_within_noise_and_axis_check():
    rng = np.random.default_rng(7)
    clock = Clock()
    noise = np.array([0.05, 0.05, 0.08, 2e-3, 2e-3, 1.5e-3])
    S = np.eye(6) + np.diag([0.02, -0.01, 0.015, 0.0, 0.03, -0.02])
    S[0, 1] = 0.01  # fx sees 1 % of fy
    dev = FakeFT(clock, rng, bias=[1.2, -0.7, 3.1, 0.05, -0.02, 0.01], noise=noise, sensitivity=S)
    res = proc.calibrate_ft(
        NoTruth(dev), dev.step, known_loads=standard_loads(), apply_load=dev.apply
    )
    err = np.abs(res.bias - dev.ground_truth_bias)
    assert np.all(err < noise), err / noise
    np.testing.assert_allclose(dev.bias, res.bias)  # the sensor now removes it
    np.testing.assert_allclose(res.check.gain_error, np.diag(S) - 1, atol=3e-3)
    assert res.check.crosstalk[0, 1] == pytest.approx(0.01 * 80 / 80, abs=3e-3)
    assert dev.load.tolist() == [0.0] * 6  # load removed at the end
    sec = res.section("d")
    assert sec.max_crosstalk == pytest.approx(res.check.max_crosstalk)


def test_ft_refuses_a_touched_handle():
    rng = np.random.default_rng(8)
    clock = Clock()
    dev = FakeFT(clock, rng, bias=np.zeros(6), noise=np.full(6, 1e-3))
    dev.drift = np.array([0.0, 0.0, 1.0, 0, 0, 0])  # 1 N/s: someone leans on it
    with pytest.raises(NotAtRest, match=r"the handle is not at rest: fz drifts"):
        proc.calibrate_ft(dev, dev.step)
    np.testing.assert_array_equal(dev.bias, 0.0)  # nothing applied


def _random_pose(rng):
    A = rng.normal(size=(3, 3))
    Q, R = np.linalg.qr(A)
    Q = Q @ np.diag(np.sign(np.diag(R)))
    if np.linalg.det(Q) < 0:
        Q[:, 0] *= -1
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Q, rng.uniform(-0.5, 0.5, 3)
    return T


def test_master_registration_within_1mm_and_half_a_degree():
    worst = (0.0, 0.0)
    for seed in range(5):
        rng = np.random.default_rng(seed)
        T_true = _random_pose(rng)
        clock = Clock()
        m = FakeMaster(clock, rng, T_true)
        res = proc.calibrate_master(m, m.step, m.guide)
        T = res.registration.T_monitor_tracker
        dR = T[:3, :3] @ T_true[:3, :3].T
        ang = math.degrees(math.acos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
        # translation error as seen at the workspace (the tracker origin may be far)
        p = np.linalg.inv(T_true)[:3, 3]  # monitor origin in the tracker frame
        d = np.linalg.norm((T @ np.append(p, 1))[:3])
        assert ang < 0.5 and d < 1e-3, (seed, ang, d)
        worst = (max(worst[0], d), max(worst[1], ang))
    print("worst translation [mm]", worst[0] * 1e3, "rotation [deg]", worst[1])


def test_master_must_hold_still_at_the_origin():
    rng = np.random.default_rng(3)
    clock = Clock()
    m = FakeMaster(clock, rng, np.eye(4))

    def bad_guide(step):
        m.guide("+x" if step == "origin" else step)

    with pytest.raises(CalibrationError, match="held still"):
        proc.calibrate_master(m, m.step, bad_guide)


def test_homing_offsets_from_hard_stops():
    clock = Clock()
    offsets = np.array([0.05, -0.12, 0.3])
    stops = np.array([0.8, -0.9, 1.0])
    dev = FakeStopMotors(clock, offsets, stops)
    res = proc.home_axes(
        NoTruth(dev), dev.step, {"m0": 0.8, "m1": -0.9, "m2": 1.0}, threshold=0.1, speed=0.2
    )
    got = np.array([res.offsets[n] for n in ("m0", "m1", "m2")])
    # the encoder stops at the stop, so the stall position is the stop seen by the encoder
    np.testing.assert_allclose(got, offsets, atol=1e-9)
    np.testing.assert_allclose(dev.read().position, offsets, atol=1e-9)  # back where it started


def test_homing_without_a_stop_names_the_axis():
    clock = Clock()
    dev = FakeStopMotors(clock, [0.0], [5.0])  # the stop is beyond the command limit
    with pytest.raises(CalibrationDidNotConverge, match=r"DOF 'm0': no hard stop found"):
        proc.home_axes(dev, dev.step, {"m0": 1.5}, threshold=0.1, speed=1.0)


class _Wrist(JointActuators):
    """7 arm joints that stand where they are commanded (1 ms periods)."""

    def __init__(self, clock):
        lower = np.full(7, -2.9)
        super().__init__("fake-arm", tuple(f"j{i}" for i in range(1, 8)), lower, -lower,
                         np.full(7, 1.4), 1e-3)  # fmt: skip
        self.clock, self.q = clock, np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0])

    def now(self):
        return self.clock.t

    def _command(self, position):
        self.q = position.copy()

    def _read(self):
        z = np.zeros(7)
        return JointState(self.clock.t, self.q.copy(), z, z)


def _wrist_rotation(q):
    """The sensor's rotation: joints 5, 6, 7 as z-y-x turns (any map serves the fit)."""
    from i2snake.model.chain import rpy_matrix

    return rpy_matrix((q[6], q[5], q[4]))


class _WeighingFT(FakeFT):
    """A payload's weight at the wrist's pose; its samples stop coming during ``gaps``
    (reads by index): the newest sample ages and the sensor reads stale (max_age 20 ms)."""

    def __init__(self, clock, arm, mass, com, gaps):
        super().__init__(clock, np.random.default_rng(5), [0.3, -0.2, 0.5, 0.01, 0.0, -0.02],
                         [0.01] * 3 + [1e-4] * 3)  # fmt: skip
        self.max_age = 0.02
        self.arm, self.mass, self.com, self.gaps = arm, mass, com, gaps
        self.reads = self.stale = 0
        self._t_newest = 0.0

    def _read(self):
        from i2snake.calibration.payload import gravity_wrench

        self.reads += 1
        if not any(a <= self.reads < b for a, b in self.gaps):
            self._t_newest = self.clock.t
            self.apply(gravity_wrench(_wrist_rotation(self.arm.q), self.mass, self.com, G))
        else:
            self.stale += self.clock.t - self._t_newest > self.max_age
        w = super()._read()
        return Wrench(self._t_newest, w.force, w.torque)


G = (0.0, 0.0, -9.81)


def _payload_run(gaps):
    clock = Clock()
    arm = _Wrist(clock)
    q0 = arm.q.copy()
    ft = _WeighingFT(clock, arm, 1.2, (0.004, -0.003, 0.07), gaps)

    def advance():
        clock.t += 1e-3

    cfg = proc.PayloadConfig(settle=50, samples=100)
    try:
        return proc.calibrate_payload(arm, ft, advance, _wrist_rotation, G, config=cfg), ft
    finally:
        assert np.allclose(arm.q, q0), arm.q - q0  # the arm came back, whatever happened


def test_a_payload_pose_waits_out_a_stale_sensor_and_stops_on_one_that_is_gone():
    """The F/T samples stop for 0.3 s in the middle of a pose (a busy network or host; on
    the emulator it was one 80.2 ms gap): the pose waits for fresh ones — stale readings are
    not samples — and the payload is found as without the gap.  Stale for longer than
    ``stale_patience`` (0.5 s), the sensor is gone: the calibration stops, and the arm is
    brought back to its start."""
    from i2snake.backends.base import StaleData

    clean, _ = _payload_run([])
    gap = (350, 650)  # reads: the third pose's samples (100 a pose)
    found, ft = _payload_run([gap])
    assert ft.stale > 200, ft.stale  # the readings were stale (not merely repeated)
    assert found.fit.mass == pytest.approx(1.2, abs=2e-3)
    assert np.allclose(found.fit.com, (0.004, -0.003, 0.07), atol=5e-4), found.fit.com
    assert found.fit.mass == pytest.approx(clean.fit.mass, abs=1e-3)
    assert len(found.q_arm) == len(clean.q_arm)
    with pytest.raises(StaleData):
        _payload_run([(350, 10**9)])


def test_the_ft_bias_waits_out_a_stale_sensor_too():
    """``calibrate ft`` the same way: 0.3 s without samples amid the bias's 400, then the
    sensor gone for good."""
    from i2snake.backends.base import StaleData

    def run(gaps):
        clock = Clock()
        arm = _Wrist(clock)
        ft = _WeighingFT(clock, arm, 0.0, (0.0, 0.0, 0.0), gaps)

        def advance():
            clock.t += 1e-3

        return proc.calibrate_ft(ft, advance, samples=400), ft

    res, ft = run([(150, 450)])
    assert ft.stale > 200, ft.stale
    assert res.rest.samples == 400
    assert np.allclose(res.bias, ft.ground_truth_bias, atol=3e-3), res.bias
    with pytest.raises(StaleData):
        run([(150, 10**9)])


@pytest.mark.parametrize("at", [75, 260, 2000, 3000])
def test_a_payload_run_stopped_anywhere_brings_the_arm_back_within_its_speed(at):
    """Ctrl-C at the ``at``-th period: at the first pose (the start itself), early and late
    in the ramp to the second, while sampling at the second, in the ramp to the third.  The
    return starts from the last command taken.  It started from the pose before, a jump the
    arm refused mid-ramp ('joint 6 velocity = 322 rad/s'), and the arm stayed."""
    clock = Clock()
    arm = _Wrist(clock)
    q0 = arm.q.copy()
    ft = _WeighingFT(clock, arm, 1.2, (0.004, -0.003, 0.07), [])
    calls = [0]
    steps = [q0]
    taken = arm._command
    arm._command = lambda q: (steps.append(q.copy()), taken(q))  # every command the arm took

    def advance():
        calls[0] += 1
        if calls[0] == at:
            raise KeyboardInterrupt
        clock.t += 1e-3

    cfg = proc.PayloadConfig(settle=50, samples=100)
    with pytest.raises(KeyboardInterrupt):
        proc.calibrate_payload(arm, ft, advance, _wrist_rotation, G, config=cfg)
    np.testing.assert_allclose(arm.q, q0, atol=1e-12)  # back where it started
    assert len(steps) > at  # it moved back (it did not stop where it was)
    speed = np.abs(np.diff(np.array(steps), axis=0)).max() / 1e-3
    assert speed <= cfg.speed_fraction * 1.4 * (1 + 1e-9), speed
