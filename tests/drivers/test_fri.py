"""FRI: the hand-written protobuf codec, and the client against the loopback controller emulator."""

from __future__ import annotations

import dataclasses
import struct
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from i2snake.drivers.fri import FriArm, FriControllerEmulator, controller_socket
from i2snake.drivers.fri import codec as fc

from i2snake.backends.base import ArmSession, DeviceFault, LinkQuality
from i2snake.config.hardware import Fri
from i2snake.config.platform import load_platform
from i2snake.testing import check_backend

from .conftest import wait_until

PLATFORM = load_platform()
LOWER = np.array([lo for lo, _ in PLATFORM.arm.joint_limits])
UPPER = np.array([hi for _, hi in PLATFORM.arm.joint_limits])
VEL = np.array(PLATFORM.arm.velocity_limits)
Q0 = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])


def monitor(**kw) -> fc.MonitorMessage:
    base = dict(
        sequence_counter=7,
        session_state=fc.SessionState.COMMANDING_ACTIVE,
        quality=fc.ConnectionQuality.GOOD,
        measured_position=tuple(Q0),
        measured_torque=(1.0,) * 7,
        commanded_position=tuple(Q0 + 0.01),
        commanded_torque=(0.0,) * 7,
        external_torque=(0.5,) * 7,
        timestamp_sec=1_700_000_000,
        timestamp_nanosec=123_456_789,
        ipo_position=tuple(Q0 + 0.02),
        client_command_mode=fc.ClientCommandMode.POSITION,
        overlay_type=1,
        tracking_performance=1.0,
        drive_states=(2,) * 7,
    )
    base.update(kw)
    return fc.MonitorMessage(**base)


def test_monitor_round_trip_fri1_keeps_commanded_position_and_end_of_message():
    m = monitor()
    data = fc.encode_monitor(m, version=1)
    assert fc.decode_monitor(data) == m
    end = fc._msg(fc.parse(data), 15)
    assert fc._int(end, 1) == len(data)  # messageLength counts the whole message


def test_fri2_drops_the_fields_removed_in_2x():
    data = fc.encode_monitor(monitor(), version=2)
    f = fc.parse(data)
    assert 15 not in f and 3 not in fc._msg(f, 3)
    d = fc.decode_monitor(data)
    assert d.commanded_position == () and d.measured_position == tuple(Q0)


def test_wire_bytes_of_the_header_are_protobuf():
    data = fc.encode_command(fc.CommandMessage(1, 300, (0.0,) * 7), version=2)
    # field 1 (header), length-delimited: 0x0A, then messageIdentifier 0x34001 as a varint
    assert data[0] == 0x0A
    assert data[2:6] == bytes([0x08, 0x81, 0x80, 0x0D])
    # reflected counter 300 = varint AC 02 (field 3 → key 0x18)
    assert bytes([0x18, 0xAC, 0x02]) in data[:12]
    # joint positions: unpacked repeated double (key 0x09 + 8 bytes each), as the SDK writes
    assert data.count(bytes([0x09]) + struct.pack("<d", 0.0)) == 7


def test_packed_joint_values_and_unknown_fields_are_accepted():
    packed = fc._sub(1, fc._key(1, fc.LENGTH) + fc._varint(56) + struct.pack("<7d", *Q0))
    cmd = fc._header(fc.COMMAND_MESSAGE_ID, 5, 4) + fc._sub(2, packed) + fc._uint(99, 1)
    d = fc.decode_command(cmd)
    assert d.joint_position == tuple(Q0) and (d.sequence_counter, d.reflected_sequence_counter) == (
        5,
        4,
    )


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\x0a",
        b"\xff" * 11,
        fc.encode_command(fc.CommandMessage(1, 1, (0.0,) * 7))[:-3],
        fc.encode_command(fc.CommandMessage(1, 1, (0.0,) * 7)),
        b"\x00\x01",
    ],
)
def test_malformed_monitor_messages_raise_the_codec_error(data):
    with pytest.raises(fc.MalformedMessage):
        fc.decode_monitor(data)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_crash_the_decoder(data):
    try:
        fc.decode_monitor(data)
    except fc.MalformedMessage:
        pass


@pytest.fixture
def arm():
    # controller_port 0: any port of the controller's host, so that each test's emulators can
    # send from ports of their own (the port filter has tests of its own below)
    # max_age: a loaded CI machine may starve the receive thread for tens of ms
    cfg = Fri(
        controller_host="127.0.0.1", controller_port=0, port=0, bind_host="127.0.0.1", max_age=1.0
    )
    a = FriArm("iiwa", cfg, LOWER, UPPER, VEL)
    yield a
    a.close()


def controller(arm: FriArm, **kw) -> FriControllerEmulator:
    return FriControllerEmulator(arm.address, Q0, VEL, **kw)


def test_passes_the_backend_contract(arm):
    with controller(arm):
        s = arm.wait_for_session(ArmSession.COMMANDING_ACTIVE, timeout=10)
        assert s.quality >= LinkQuality.GOOD
        np.testing.assert_allclose(s.position, Q0, atol=1e-9)
        check_backend(arm, advance=lambda: time.sleep(0.02))


@pytest.mark.parametrize("version", [1, 2])
def test_every_cycle_is_answered_and_the_arm_follows(arm, version):
    arm.version = version
    with controller(arm, version=version) as emu:
        arm.wait_for_session(timeout=10)
        target = Q0 + 0.2  # far: the client approaches it at the velocity limit, cycle by cycle
        arm.command(Q0)
        arm._target = target.copy()  # as if commanded long ago: the client must rate-limit
        wait_until(
            lambda: np.abs(arm.read().position - target).max() < 1e-3, what="the arm at the target"
        )
        assert emu.violations == 0 and emu.aborts == 0
        assert emu.malformed == 0 and emu.commands > 100
        # one command per monitoring message received, reflecting its sequence counter
        assert abs(arm.stats.sent - arm.stats.received) <= 1


def test_ten_percent_loss_keeps_the_session_and_reports_quality(arm):
    with controller(arm, loss=0.10, seed=3) as emu:
        arm.wait_for_session(timeout=10)
        start = emu.cycles
        q = arm.read().position.copy()
        while emu.cycles - start < 1500:
            s = arm.read()
            assert s.session is ArmSession.COMMANDING_ACTIVE
            q = q + 1e-4
            arm.command(q)
            time.sleep(0.002)
        assert emu.aborts == 0
        assert arm.read().quality in (LinkQuality.GOOD, LinkQuality.EXCELLENT)
        assert arm.stats.quality_counts["GOOD"] > 0
        assert 0.05 < arm.stats.loss_ratio() < 0.2  # ≈ the 10 % the emulator dropped


def test_quality_below_good_holds(arm):
    with controller(arm) as emu:
        arm.wait_for_session(timeout=10)
        arm.command(arm.read().position)
        emu.force_quality(fc.ConnectionQuality.FAIR)
        wait_until(lambda: arm.read().quality is LinkQuality.FAIR, what="quality FAIR")
        with pytest.raises(DeviceFault, match="quality FAIR"):
            arm.command(arm.read().position)
        wait_until(
            lambda: arm.read().session is not ArmSession.COMMANDING_ACTIVE,
            what="the session to drop",
        )
        held = arm.read().position
        time.sleep(0.05)
        np.testing.assert_allclose(arm.read().position, held, atol=1e-6)
        emu.force_quality(None)  # the link recovers: the controller commands again
        arm.wait_for_session(timeout=10)
        arm.reset_command_history()
        arm.command(arm.read().position)


def test_heavy_loss_drops_quality_and_commanding(arm):
    with controller(arm, seed=5) as emu:
        arm.wait_for_session(timeout=10)
        emu.set_loss(0.6)
        wait_until(lambda: arm.read().quality < LinkQuality.GOOD, what="quality below GOOD")
        wait_until(lambda: emu.aborts >= 1, what="commanding aborted")
        with pytest.raises(DeviceFault):
            arm.command(arm.read().position)


def test_malformed_and_foreign_datagrams_are_dropped_and_counted(arm):
    with controller(arm) as emu:
        arm.wait_for_session(timeout=10)
        before = arm.stats.received
        for data in (
            b"garbage",
            b"",
            fc.encode_command(fc.CommandMessage(1, 1, (0.0,) * 7)),
            fc.encode_monitor(monitor(measured_position=(0.0,) * 3)),
        ):
            emu.send_raw(data)
        wait_until(lambda: arm.stats.malformed == 4, what="4 malformed datagrams counted")
        wait_until(lambda: arm.stats.received > before + 50, what="the link to carry on")
        assert arm.read().session is ArmSession.COMMANDING_ACTIVE


def test_datagrams_from_another_host_are_ignored():
    cfg = Fri(controller_host="127.0.0.2", controller_port=0, port=0, bind_host="127.0.0.1")
    a = FriArm("iiwa", cfg, LOWER, UPPER, VEL)
    try:
        with controller(a):
            wait_until(lambda: a.stats.foreign > 10, what="foreign datagrams counted")
            assert a.stats.received == 0
            with pytest.raises(DeviceFault, match="no monitoring message"):
                a.read()
    finally:
        a.close()


def test_only_the_controllers_port_is_taken_and_answered():
    """As KUKA's SDK, which connects its socket to the controller: another sender on the
    controller's host (a stale emulator, another program) is neither the arm's state nor
    answered."""
    import socket

    ctl = controller_socket()
    cfg = Fri(
        controller_host="127.0.0.1",
        controller_port=ctl.getsockname()[1],
        port=0,
        bind_host="127.0.0.1",
        max_age=1.0,
    )
    a = FriArm("iiwa", cfg, LOWER, UPPER, VEL)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    other.settimeout(0.2)
    try:
        with FriControllerEmulator(a.address, Q0, VEL, sock=ctl):
            a.wait_for_session(timeout=10)
            assert a.stats.foreign == 0
            far = monitor(sequence_counter=1 << 30, measured_position=tuple(Q0 + 0.3))
            for _ in range(5):
                other.sendto(fc.encode_monitor(far), a.address)
            wait_until(lambda: a.stats.foreign == 5, what="5 datagrams dropped as foreign")
            with pytest.raises(TimeoutError):
                other.recvfrom(2048)  # not answered
            np.testing.assert_allclose(a.read().position, Q0, atol=1e-6)
            assert a.read().session is ArmSession.COMMANDING_ACTIVE
    finally:
        other.close()
        a.close()


def test_a_controller_on_another_port_is_named_when_no_session_comes():
    silent = controller_socket()  # the port the file names; nothing sends from it
    cfg = Fri(
        controller_host="127.0.0.1",
        controller_port=silent.getsockname()[1],
        port=0,
        bind_host="127.0.0.1",
    )
    a = FriArm("iiwa", cfg, LOWER, UPPER, VEL)
    try:
        with controller(a) as emu:  # on a port of its own
            emu_port = emu.sock.getsockname()[1]
            with pytest.raises(DeviceFault) as e:
                a.wait_for_session(timeout=0.5)
        msg = str(e.value)
        assert f"from 127.0.0.1:{emu_port} dropped" in msg, msg
        assert f"controller at 127.0.0.1:{silent.getsockname()[1]}" in msg, msg
        assert "controller_port" in msg and a.stats.received == 0
    finally:
        silent.close()
        a.close()


def test_stale_when_the_controller_stops():
    from i2snake.backends.base import StaleData

    a = FriArm(
        "iiwa",
        Fri(controller_host="127.0.0.1", controller_port=0, port=0, bind_host="127.0.0.1"),
        LOWER,
        UPPER,
        VEL,
    )
    try:
        with controller(a):
            a.wait_for_session(timeout=10)
        time.sleep(0.05)  # > max_age (20 ms): the controller went silent
        with pytest.raises(StaleData, match="iiwa"):
            a.read()
        with pytest.raises(StaleData):
            a.command(Q0)
    finally:
        a.close()


def test_close_sends_hold_then_stops(arm):
    with controller(arm) as emu:
        arm.wait_for_session(timeout=10)
        arm.command(arm.read().position)
        arm.close()
        time.sleep(0.02)  # the last answers may still be in flight
        n = emu.commands
        time.sleep(0.05)
        assert emu.commands == n  # no more answers
        assert emu.violations == 0


def test_config_version_is_used():
    cfg = dataclasses.replace(
        Fri(controller_host="127.0.0.1", controller_port=0, port=0, bind_host="127.0.0.1"),
        version=2,
    )
    a = FriArm("iiwa", cfg, LOWER, UPPER, VEL)
    try:
        assert a.version == 2
    finally:
        a.close()


class _HandController:
    """A controller socket on loopback that sends one monitoring datagram at a time and
    returns the client's answer (None if it does not answer)."""

    def __init__(self, arm: FriArm) -> None:
        import socket

        self.arm = arm
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)

    def send(self, seq: int, q, ms: int) -> fc.CommandMessage | None:

        m = monitor(
            sequence_counter=seq,
            session_state=fc.SessionState.MONITORING_READY,
            measured_position=tuple(q),
            ipo_position=tuple(q),
            timestamp_nanosec=ms * 1_000_000,
        )
        self.sock.sendto(fc.encode_monitor(m), self.arm.address)
        try:
            return fc.decode_command(self.sock.recvfrom(4096)[0])
        except TimeoutError:
            return None

    def close(self) -> None:
        self.sock.close()


@pytest.fixture(params=["127.0.0.1"])
def hand_arm(request):
    """An FriArm and a hand-driven controller; ``controller_host`` from the parameter."""
    cfg = Fri(
        controller_host=request.param, controller_port=0, port=0, bind_host="127.0.0.1", max_age=5.0
    )
    a = FriArm("iiwa", cfg, LOWER, UPPER, VEL)
    ctl = _HandController(a)
    yield a, ctl
    ctl.close()
    a.close()


@pytest.mark.parametrize("bad", [np.nan, np.inf, 1e300, 7.0])
def test_non_finite_or_absurd_joint_values_are_malformed_and_not_answered(hand_arm, bad):
    arm, ctl = hand_arm
    assert ctl.send(1, Q0, 1) is not None
    q = Q0.copy()
    q[3] = bad
    assert ctl.send(2, q, 2) is None  # neither taken as the arm's state nor echoed back
    assert arm.stats.malformed == 1
    np.testing.assert_array_equal(arm.read().position, Q0)
    assert ctl.send(3, Q0, 3) is not None  # the next good one: the velocity is not polluted
    np.testing.assert_array_equal(arm.read().velocity, np.zeros(7))


def test_an_older_datagram_is_dropped_and_a_restarted_counter_followed(hand_arm):
    arm, ctl = hand_arm
    assert ctl.send(10, Q0 + 0.1, 10) is not None
    assert ctl.send(5, Q0 - 0.1, 5) is None  # reordered by the network: older than the newest
    np.testing.assert_allclose(arm.read().position, Q0 + 0.1)
    assert ctl.send(11, Q0 + 0.1, 11) is not None
    assert arm.stats.lost == 0 and arm.stats.out_of_order == 1
    # the controller restarts: its counter is behind from now on, RESYNC_AFTER times in a row
    from i2snake.drivers.fri.client import RESYNC_AFTER

    answers = [ctl.send(k, Q0 + 0.2, 20 + k) for k in range(1, RESYNC_AFTER + 2)]
    assert answers[: RESYNC_AFTER - 1] == [None] * (RESYNC_AFTER - 1)
    assert all(a is not None for a in answers[RESYNC_AFTER - 1 :])
    assert arm.stats.resyncs == 1
    np.testing.assert_allclose(arm.read().position, Q0 + 0.2)


@pytest.mark.parametrize("hand_arm", ["localhost"], indirect=True)
def test_a_controller_host_name_is_resolved(hand_arm):
    arm, ctl = hand_arm
    assert ctl.send(1, Q0, 1) is not None and arm.stats.foreign == 0


def test_a_port_in_use_is_a_one_line_fault_and_leaves_no_socket():
    import gc
    import socket

    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    port = taken.getsockname()[1]
    try:
        cfg = Fri(controller_host="127.0.0.1", controller_port=0, port=port, bind_host="127.0.0.1")
        with pytest.raises(DeviceFault, match="cannot bind"):
            FriArm("iiwa", cfg, LOWER, UPPER, VEL)
        gc.collect()
        leaked = [
            o
            for o in gc.get_objects()
            if type(o) is socket.socket
            and o.fileno() != -1
            and o is not taken
            and o.family == socket.AF_INET
            and o.type == socket.SOCK_DGRAM
            and o.getsockname() == ("0.0.0.0", 0)
        ]
        assert not leaked
    finally:
        taken.close()
