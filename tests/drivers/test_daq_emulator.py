"""The emulated NI DAQ under the real DAQ driver: the paper's Mini40 on a USB-6009."""

from __future__ import annotations

import time

import numpy as np
import pytest
from i2snake.drivers.ati import DaqForceSensor, load_calibration
from i2snake.drivers.ati.daq import QUEUE_SAMPLES
from i2snake.drivers.ati.daq_emulator import DaqVoltageEmulator

from i2snake.backends.base import DeviceFault, StaleData
from i2snake.config.hardware import NiDaq
from i2snake.errors import InvalidInput
from i2snake.resources import synthetic_ft_calibration
from i2snake.testing import check_backend

RATE = 8000.0


@pytest.fixture
def cal():
    return load_calibration(synthetic_ft_calibration())


def _put(src, force, torque=(0.0, 0.0, 0.0)):
    """Load the transducer and wait for a sample taken under the load (a sample comes every
    1/rate: the one read right after set_wrench may be older than it)."""
    src.set_wrench(np.asarray(force, float), np.asarray(torque, float))
    time.sleep(2.0 / RATE)


def _sensor(cal, **kw):
    src = DaqVoltageEmulator(cal, rate=RATE, **kw)
    return src, DaqForceSensor("daq", cal, src, NiDaq(rate=RATE, max_age=0.01))


def test_the_driver_reads_back_the_load_through_the_calibration_matrix(cal, rng):
    bias = rng.uniform(-0.4, 0.4, cal.gauges)
    src, s = _sensor(cal, bias=bias)
    np.testing.assert_allclose(s.bias_gauges(5), bias, atol=1e-12)
    w = np.array([1.5, -2.0, 7.0, 0.05, -0.1, 0.02])
    _put(src, w[:3], w[3:])
    np.testing.assert_allclose(s.read().vector, w, atol=1e-9)
    # independently of the driver: the gauges carry V_bias + M⁻¹ w (ATI's V = M⁻¹ F)
    _, v = src.read()
    np.testing.assert_allclose(v, bias + np.linalg.solve(cal.matrix, w), atol=1e-12)
    _put(src, np.zeros(3))
    check_backend(s, advance=lambda: time.sleep(0.002))
    assert src.closed


def test_a_block_holds_every_sample_on_the_sample_clock(cal):
    src, s = _sensor(cal)
    _put(src, [0.0, 0.0, 3.0])
    s.read_block(QUEUE_SAMPLES)
    t0 = time.monotonic()
    time.sleep(0.05)
    b = s.read_block(QUEUE_SAMPLES)
    waited = time.monotonic() - t0
    assert b.dropped == 0
    assert 0.05 * RATE - 2 <= len(b.t) <= waited * RATE + 2
    np.testing.assert_allclose(np.diff(b.t), 1.0 / RATE, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.wrench[:, 2], 3.0, atol=1e-9)
    # more than the NI source's queue between reads: its newest, the others counted as lost
    time.sleep(2 * QUEUE_SAMPLES / RATE)
    before = src.samples
    b2 = s.read_block(4 * QUEUE_SAMPLES)
    assert len(b2.t) == QUEUE_SAMPLES
    assert b2.dropped == src.samples - before - QUEUE_SAMPLES > 0
    assert b2.t[0] > b.t[-1]
    # and a bound below it: the oldest go
    time.sleep(0.01)
    b3 = s.read_block(10)
    assert len(b3.t) == 10 and b3.dropped > 0 and b3.t[-1] >= b2.t[-1] + 10 / RATE - 1e-9


def test_a_stalled_daq_is_stale_then_reads_again(cal):
    src, s = _sensor(cal)
    s.read()
    src.stall(0.1)
    time.sleep(0.03)
    with pytest.raises(StaleData):
        s.read()
    time.sleep(0.1)
    assert np.all(np.isfinite(s.read().vector))


def test_the_samples_of_a_stall_are_lost_however_late_the_next_read(cal):
    """Nobody read during the stall: the next read delivered samples timed inside it."""
    src, s = _sensor(cal)
    s.read_block(QUEUE_SAMPLES)
    t_stall = time.monotonic()
    src.stall(0.05)
    time.sleep(0.08)
    b = s.read_block(4 * QUEUE_SAMPLES)
    assert len(b.t) > 0 and b.dropped == 0
    inside = (b.t > t_stall + 2 / RATE) & (b.t < t_stall + 0.05 - 2 / RATE)
    assert not inside.any(), b.t[inside][:3]
    assert b.t[-1] > t_stall + 0.05  # and it samples again after it
    s.close()
    with pytest.raises(DeviceFault, match="read after close"):
        src.read_block(10)


def test_beyond_the_rating_or_the_input_range_reads_saturated(cal):
    src, s = _sensor(cal)
    _put(src, [0.0, 0.0, 10.0])
    assert not s.read().saturated
    _put(src, [0.0, 0.0, 1.05 * cal.max[2]])
    assert s.read().saturated
    _put(src, [0.0, 0.0, 1e6])  # the gauges at the rail, as an ADC clips
    _, v = src.read()
    assert np.abs(v).max() == pytest.approx(10.0)
    assert s.read().saturated


def test_bad_settings_are_refused(cal):
    with pytest.raises(InvalidInput, match="rate"):
        DaqVoltageEmulator(cal, rate=0.0)
    with pytest.raises(InvalidInput, match="noise"):
        DaqVoltageEmulator(cal, noise=-1.0)
