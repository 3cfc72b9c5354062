"""The EPOS2 codec against values from the protocol facts and independent arithmetic."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from i2snake.drivers.busload import bus_load, frame_bits
from i2snake.drivers.epos2 import codec as c

from i2snake.config.hardware import Epos2Axis


@pytest.mark.parametrize(
    ("statusword", "state"),
    [  # a real EPOS enable trace (machinekit#589) and the EPOS state table
        (0x0740, c.State402.SWITCH_ON_DISABLED),
        (0x0721, c.State402.READY_TO_SWITCH_ON),
        (0x0723, c.State402.SWITCHED_ON),
        (0x0737, c.State402.OPERATION_ENABLED),
        (0x0108, c.State402.FAULT),
        (0x0117, c.State402.QUICK_STOP_ACTIVE),
        (0x011F, c.State402.FAULT_REACTION_ACTIVE),
        (0x4123, c.State402.SWITCHED_ON),  # maxon "refresh" reads as switched on
    ],
)
def test_statusword_decodes_to_the_epos_state(statusword, state):
    assert c.decode_state(statusword) is state


def test_emulator_statuswords_decode_back_to_their_state():
    for state, sw in c.STATUSWORD_OF_STATE.items():
        assert c.decode_state(sw | c.SW_OFFSET_CURRENT_MEASURED | c.SW_REMOTE) is state


@pytest.mark.parametrize(
    ("cw", "prev", "cmd"),
    [
        (0x0006, 0, c.Command402.SHUTDOWN),
        (0x0007, 0, c.Command402.SWITCH_ON),
        (0x000F, 0, c.Command402.ENABLE_OPERATION),
        (0x001F, 0x000F, c.Command402.ENABLE_OPERATION),
        (0x0000, 0, c.Command402.DISABLE_VOLTAGE),
        (0x0002, 0, c.Command402.QUICK_STOP),
        (0x0080, 0x0000, c.Command402.FAULT_RESET),
        (0x0080, 0x0080, c.Command402.DISABLE_VOLTAGE),  # no rising edge: not a reset
    ],
)
def test_controlword_commands(cw, prev, cmd):
    assert c.decode_command(cw, prev) is cmd


def test_emcy_round_trip_and_names():
    e = c.decode_emcy(bytes([0x11, 0x86, 0x01, 0, 0, 0, 0, 0]))
    assert (e.code, e.register, e.name, e.is_reset) == (0x8611, 0x01, "following error", False)
    assert c.decode_emcy(c.encode_emcy(c.Emcy(0x8130, 0x11))).name == "heartbeat / life guard error"
    assert c.decode_emcy(bytes(8)).is_reset
    assert "0xABCD" in c.emcy_name(0xABCD)


@pytest.mark.parametrize("data", [b"", b"\x11\x86", bytes(9)])
def test_malformed_emcy_is_rejected(data):
    with pytest.raises(c.MalformedFrame):
        c.decode_emcy(data)


@given(
    sw=st.integers(0, 0xFFFF), pos=st.integers(-(2**31), 2**31 - 1), cur=st.integers(-32768, 32767)
)
def test_feedback_pdo_round_trip(sw, pos, cur):
    fb = c.Feedback(sw, pos, cur)
    data = c.encode_feedback(fb)
    assert len(data) == 8
    assert c.decode_feedback(data) == fb


def test_setpoint_pdo_layout_is_little_endian_controlword_then_int32():
    data = c.encode_setpoint(c.SetPoint(0x000F, -2))
    assert data == bytes([0x0F, 0x00, 0xFE, 0xFF, 0xFF, 0xFF])
    with pytest.raises(c.MalformedFrame):
        c.decode_setpoint(data[:5])
    with pytest.raises(c.MalformedFrame):
        c.decode_feedback(data)


def test_heartbeat_states():
    assert c.decode_heartbeat(b"\x05") == 0x05
    assert c.decode_heartbeat(b"\x7f") == 0x7F
    for bad in (b"", b"\x05\x05", b"\x33"):
        with pytest.raises(c.MalformedFrame):
            c.decode_heartbeat(bad)


def test_counts_per_rad_includes_quadrature_gear_and_transmission():
    a = Epos2Axis(
        name="x",
        node_id=1,
        encoder_lines=512,
        gear_ratio=24.0,
        transmission=1.8,
        sign=-1,
        offset=0.1,
    )
    assert a.counts_per_rad == pytest.approx(512 * 4 * 24 * 1.8 / (2 * math.pi))
    s = c.AxisScale.of(a)
    # one joint turn = 4·512 qc per motor turn × 24 motor turns per output turn × 1.8
    assert s.to_counts(0.1 + 2 * math.pi) == -round(512 * 4 * 24 * 1.8)
    q = np.random.default_rng(0).uniform(-1, 1, 20)
    back = np.array([s.to_rad(s.to_counts(v)) for v in q])
    assert np.abs(back - q).max() <= 0.5 / a.counts_per_rad + 1e-12
    # 1 rad/s at the joint = 24·1.8/(2π) motor turns/s = that × 60 rpm
    assert s.to_rpm(1.0) == round(24 * 1.8 / (2 * math.pi) * 60)


def test_mapping_entry_format():
    assert c.mapping_entry(0x6064, 0, 32) == 0x6064_0020
    assert c.mapping_entry(0x6040, 0, 16) == 0x6040_0010


def test_frame_bits_with_worst_case_stuffing():
    # 47 + 8n bits, plus floor((34 + 8n - 1) / 4) stuff bits
    assert [frame_bits(n) for n in (0, 1, 6, 8)] == [55, 65, 115, 135]
    assert [frame_bits(n, worst_case_stuffing=False) for n in (0, 8)] == [47, 111]
    with pytest.raises(ValueError):
        frame_bits(9)


def test_bus_load_of_the_snake_and_instrument_buses():
    snake = bus_load("snake", 7, heartbeat_period=0)
    assert snake.bits_per_cycle == 55 + 7 * (115 + 135) == 1805
    assert snake.load == pytest.approx(1805 * 100 / 1e6)
    assert snake.max_rate == pytest.approx(1e6 / 1805)
    inst = bus_load("instruments", 10, heartbeat_period=0.01, masters=2)
    assert inst.heartbeat_bits_per_s == pytest.approx(12 * 65 / 0.01)
    assert inst.load == pytest.approx((2555 * 100 + 12 * 6500) / 1e6)
    one = bus_load("all", 17, heartbeat_period=0)
    assert one.bits_per_cycle == 55 + 17 * 250  # one SYNC for all 17 axes
    assert one.cycle_time == pytest.approx(4.305e-3)
