"""The tip EM sensor driver (PLUS TRANSFORM over OpenIGTLink) against a loopback server."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pyigtl")

from i2snake.drivers.igtl import IgtlTipSensor, IgtlTransformEmulator

from i2snake.backends.base import DeviceFault
from i2snake.config.hardware import IgtlTip

from .conftest import wait_until


def _pose(angle: float, p_m) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = p_m
    return T


def test_tip_pose_in_metres_only_from_its_device_and_bad_ones_dropped():
    state = {"tip": _pose(0.3, [0.012, -0.004, 0.081])}
    emu = IgtlTransformEmulator(
        {"TipToSnakeBase": lambda: state["tip"], "StylusToTracker": lambda: _pose(1.0, [1, 2, 3])},
        rate=200.0,
    )
    try:
        cfg = IgtlTip(host="127.0.0.1", port=emu.port, device="TipToSnakeBase", max_age=0.5)
        sensor = IgtlTipSensor(cfg)
        try:
            assert sensor.name == f"tip sensor TipToSnakeBase@127.0.0.1:{emu.port}"
            m = sensor.read()
            # sent in mm, float32 on the wire: back in metres
            np.testing.assert_allclose(m.T_base_tip, state["tip"], atol=1e-6)
            wait_until(lambda: (sensor.read(), sensor.stats.other)[1] > 0, what="the other name")
            bad = state["tip"].copy()
            bad[:3, :3] *= 1.1  # not a rotation
            good = m.T_base_tip
            state["tip"] = bad
            wait_until(lambda: (sensor.read(), sensor.stats.malformed)[1] > 0, what="a bad one")
            np.testing.assert_allclose(sensor.read().T_base_tip, good, atol=1e-6)
        finally:
            sensor.close()
    finally:
        emu.close()


def test_no_tip_transform_is_a_device_fault_naming_the_device_and_address():
    emu = IgtlTransformEmulator({"SomethingElse": lambda: np.eye(4)}, rate=100.0)
    try:
        cfg = IgtlTip(host="127.0.0.1", port=emu.port, device="TipToSnakeBase")
        with pytest.raises(DeviceFault, match=f"TipToSnakeBase.*127.0.0.1:{emu.port}"):
            IgtlTipSensor(cfg, connect_timeout=0.3)
    finally:
        emu.close()
