"""Every calibration plot writes a non-empty PNG."""

from __future__ import annotations

import numpy as np

from i2snake.calibration import plots
from i2snake.calibration import procedures as proc
from i2snake.calibration.fakes import (
    Clock,
    FakeFT,
    FakeMaster,
    FakeStopMotors,
    FakeTipSensor,
    FakeTransmission,
)
from i2snake.calibration.ft import standard_loads

PNG = b"\x89PNG\r\n\x1a\n"


def _is_png(path):
    data = path.read_bytes()
    return data[:8] == PNG and len(data) > 2000


def test_all_plots_write_pngs(tmp_path):
    rng = np.random.default_rng(0)
    clock = Clock()
    trans = FakeTransmission(clock, np.full(7, 0.05), np.full(7, 0.95))
    tend = proc.calibrate_tendons(
        trans, FakeTipSensor(trans, rng), trans.step, dofs=["roll", "distal_B"]
    )
    assert _is_png(plots.plot_tendon_fits(tend, tmp_path / "tendons.png"))

    dev = FakeFT(Clock(), rng, bias=np.ones(6), noise=np.full(6, 1e-3))
    ftr = proc.calibrate_ft(
        dev,
        dev.step,
        samples=50,
        known_loads=standard_loads(),
        apply_load=dev.apply,
        load_samples=10,
        settle=2,
    )
    assert _is_png(plots.plot_ft(ftr, tmp_path / "sub" / "ft.png"))

    m = FakeMaster(Clock(), rng, np.eye(4))
    assert _is_png(plots.plot_master(proc.calibrate_master(m, m.step, m.guide), tmp_path / "m.png"))

    mot = FakeStopMotors(Clock(), [0.1], [0.5])
    hom = proc.home_axes(mot, mot.step, {"m0": 0.5}, threshold=0.1, speed=0.5)
    assert _is_png(plots.plot_homing(hom, tmp_path / "home.png"))
