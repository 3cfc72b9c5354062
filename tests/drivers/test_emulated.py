"""The whole platform's real drivers against their emulators, from one call."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("canopen")
pytest.importorskip("pyigtl")

from i2snake.drivers.emulated import start_emulated_platform
from i2snake.drivers.epos2 import codec as c

from i2snake.backends.base import ArmSession, Pedal
from i2snake.testing import check_backend

from .conftest import wait_until


def test_start_emulated_platform_gives_working_real_drivers():
    bs, stop = start_emulated_platform(seed=1)
    try:
        emus = bs.extra["emulators"]
        assert [b.name for b in bs.all()] == [
            "snake",
            "iiwa",
            "ft_sensor",
            "master",
            "pedals",
            "instrument_left",
            "instrument_right",
        ]
        assert bs.arm.read().session is ArmSession.COMMANDING_ACTIVE
        # one bus per subsystem, one SYNC producer per bus
        assert (
            bs.snake.produce_sync
            and bs.instruments[0].produce_sync
            and not bs.instruments[1].produce_sync
        )
        assert set(emus.channels) == {"snake", "instruments"}
        assert bs.snake.group.heartbeat_timeout == pytest.approx(4 * 0.050)  # timing_margin
        # every device answers through its real protocol
        emus.force_sensor.set_wrench([0.0, 0.0, 2.0], [0.0, 0.0, 0.0])
        wait_until(lambda: abs(bs.force_sensor.read().force[2] - 2.0) < 1e-6, what="the F/T load")
        T = np.eye(4)
        T[:3, 3] = [0.1, 0.0, 0.05]
        emus.master.set_pose(T, 0.25)
        wait_until(
            lambda: np.allclose(bs.master.read().T_tracker_master, T, atol=1e-6),
            what="the master pose",
        )
        emus.pedals.press(30)  # KEY_A: the global-positioning pedal in the shipped key map
        assert bs.pedals.read().held == {Pedal.GLOBAL}
        q = bs.instruments[1].read().position
        bs.instruments[1].command(q + 0.01)
        wait_until(
            lambda: abs(bs.instruments[1].read().position[0] - q[0] - 0.01) < 1e-3,
            what="the right instrument to move on the shared SYNC",
        )
        for b in bs.all():
            check_backend(b, advance=lambda: time.sleep(0.03), close=False)
    finally:
        stop()
        stop()  # idempotent
    assert all(b.closed for b in bs.all())
    for emu in emus.can.values():  # every emulated drive was disabled by the safe stop
        assert all(d.state is c.State402.SWITCH_ON_DISABLED for d in emu._drives.values())


def test_a_daq_hardware_file_gets_the_daq_driver_on_an_emulated_daq():
    """force_sensor.kind: daq (the paper's Mini40 on an NI USB-6009) ran the Net F/T emulator
    and driver, as if the file had said netft."""
    import dataclasses

    from i2snake.drivers.ati import DaqForceSensor
    from i2snake.drivers.ati.daq_emulator import DaqVoltageEmulator

    from i2snake.config.hardware import load_hardware

    hw = load_hardware().snake_only()
    hw = dataclasses.replace(hw, force_sensor=dataclasses.replace(hw.force_sensor, kind="daq"))
    bs, stop = start_emulated_platform(hardware=hw, seed=2)
    try:
        emus = bs.extra["emulators"]
        assert isinstance(bs.force_sensor, DaqForceSensor)
        assert isinstance(emus.force_sensor, DaqVoltageEmulator)
        assert emus.force_sensor.rate == hw.force_sensor.daq.rate
        assert bs.force_sensor.max_age == pytest.approx(4 * hw.force_sensor.daq.max_age)
        emus.force_sensor.set_wrench([0.5, 0.0, 2.0], [0.0, 0.01, 0.0])
        time.sleep(2.0 / emus.force_sensor.rate)  # a sample taken under the load
        np.testing.assert_allclose(
            bs.force_sensor.read().vector, [0.5, 0.0, 2.0, 0.0, 0.01, 0.0], atol=1e-9
        )
        check_backend(bs.force_sensor, advance=lambda: time.sleep(0.01), close=False)
    finally:
        stop()
    assert emus.force_sensor.closed
