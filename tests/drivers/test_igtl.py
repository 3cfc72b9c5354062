"""The EM master over OpenIGTLink against a pyigtl server on 127.0.0.1."""

from __future__ import annotations

import math
import socket
import struct
import threading
import time

import numpy as np
import pytest

pyigtl = pytest.importorskip("pyigtl")

from i2snake.drivers.igtl import IgtlMaster, IgtlMasterEmulator, rotation_angle  # noqa: E402
from i2snake.drivers.igtl.emulator import rot_x  # noqa: E402

from i2snake.backends.base import DeviceFault, StaleData  # noqa: E402
from i2snake.config.hardware import Igtl  # noqa: E402
from i2snake.testing import check_backend  # noqa: E402

from .conftest import wait_until  # noqa: E402


def random_pose(rng) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, rng.uniform(-0.3, 0.3, 3)
    return T


@pytest.fixture
def server():
    emu = IgtlMasterEmulator(rate=100.0)
    yield emu
    emu.close()


def master(emu: IgtlMasterEmulator, **kw) -> IgtlMaster:
    return IgtlMaster("master", Igtl(host="127.0.0.1", port=emu.port, **kw), connect_timeout=10.0)


def test_passes_the_backend_contract(server):
    m = master(server, max_age=1.0)
    check_backend(m, advance=lambda: time.sleep(0.02))


def test_pose_in_metres_and_grip_from_the_two_sensors(server, rng):
    m = master(server, max_age=1.0)
    try:
        for grip in (0.0, 0.3, 0.9):
            T = random_pose(rng)
            server.set_pose(T, grip)
            # the two sensors arrive as two messages: wait for both
            wait_until(
                lambda T=T, g=grip: (
                    np.allclose(m.read().T_tracker_master, T, atol=1e-5)
                    and abs(m.read().grip - g) < 1e-4
                ),
                what="the new pose and grip",
            )
            s = m.read()
            assert s.grip == pytest.approx(grip, abs=1e-4)
            R = s.T_tracker_master[:3, :3]
            np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    finally:
        server.close()
        m.close()


def test_closed_grip_offset_is_subtracted(server):
    server.set_pose(np.eye(4), 0.5)
    m = master(server, max_age=1.0, grip_closed=0.2)
    try:
        wait_until(lambda: abs(m.read().grip - 0.3) < 1e-4, what="grip 0.3 rad")
    finally:
        server.close()
        m.close()


def test_stale_when_plus_stops_streaming(server):
    m = master(server, max_age=0.05)
    try:
        m.read()
        server.close()
        time.sleep(0.15)
        with pytest.raises(StaleData):
            m.read()
    finally:
        m.close()


def test_malformed_transforms_are_dropped_and_counted():
    emu = IgtlMasterEmulator(rate=0.0)  # we send each message by hand
    m = IgtlMaster("master", Igtl(host="127.0.0.1", port=emu.port, max_age=10.0), connect_timeout=0)
    try:
        wait_until(emu.is_connected, what="the client to connect")
        good = np.eye(4)
        good[:3, 3] = [10.0, 20.0, 30.0]  # mm
        emu.send_matrix("MasterToTracker", good)
        wait_until(lambda: (m._drain(), m.stats.transforms)[1] == 1, what="the first pose")
        bad = [
            np.full((4, 4), np.nan),
            np.diag([2.0, 2.0, 2.0, 1.0]),
            np.diag([1.0, 1.0, -1.0, 1.0]),
        ]
        for k, T in enumerate(bad):
            emu.send_matrix("MasterToTracker", T)
            wait_until(
                lambda k=k: (m.read(), m.stats.malformed)[1] == k + 1, what=f"bad transform {k}"
            )
        emu.send_message(pyigtl.StringMessage("hello", device_name="MasterToTracker"))
        emu.send_matrix("SomethingElse", good)
        wait_until(lambda: (m.read(), m.stats.other)[1] == 2, what="2 other messages")
        np.testing.assert_allclose(m.read().T_tracker_master[:3, 3], [0.01, 0.02, 0.03], atol=1e-7)
    finally:
        emu.close()
        m.close()


def test_garbage_on_the_stream_does_not_crash_and_the_link_recovers():
    """A raw server: first connection sends a broken TRANSFORM, the next one a good one."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(2)
    port = srv.getsockname()[1]
    good = pyigtl.TransformMessage(np.eye(4), device_name="MasterToTracker").pack()
    header = bytearray(good[:58])
    header[42:50] = struct.pack(">Q", 10)  # body size 10: too short for 12 floats

    def serve():
        c1, _ = srv.accept()
        c1.sendall(bytes(header) + b"\x00" * 10)
        time.sleep(0.05)
        c1.close()
        c2, _ = srv.accept()
        c2.sendall(good)
        time.sleep(1.0)
        c2.close()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    m = IgtlMaster("master", Igtl(host="127.0.0.1", port=port, max_age=10.0), connect_timeout=0)
    try:
        with pytest.raises(DeviceFault, match="no MasterToTracker"):
            m.read()
        wait_until(lambda: (m._drain(), m.stats.transforms)[1] >= 1, what="the good transform")
        assert m.stats.stream_errors >= 1 and m.stats.connects >= 2
        np.testing.assert_allclose(m.read().T_tracker_master, np.eye(4))
    finally:
        m.close()
        t.join(timeout=5)
        srv.close()


def _raw_server(serve):
    """A bare TCP server on loopback running ``serve(srv)`` in a thread; returns (port, stop)."""
    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    stop = threading.Event()
    t = threading.Thread(target=serve, args=(srv, stop), daemon=True)
    t.start()

    def finish():
        stop.set()
        t.join(timeout=5)
        srv.close()

    return srv.getsockname()[1], finish


def _both(T: np.ndarray | None = None) -> bytes:
    T = np.eye(4) if T is None else T
    return b"".join(
        pyigtl.TransformMessage(T, device_name=n).pack()
        for n in ("MasterToTracker", "JawToTracker")
    )


def test_close_returns_while_the_server_streams_without_pause():
    """pyigtl's loop read until a 10 ms silence before it looked at its stop flag: a server
    streaming faster than that made close() wait for as long as it streamed."""

    def serve(srv, stop):
        c, _ = srv.accept()
        msg = _both()
        while not stop.is_set():
            try:
                c.sendall(msg)
            except OSError:
                break
            time.sleep(0.0005)
        c.close()

    port, finish = _raw_server(serve)
    m = IgtlMaster("master", Igtl(host="127.0.0.1", port=port, max_age=1.0), connect_timeout=5)
    try:
        m.read()
        done = threading.Event()
        threading.Thread(target=lambda: (m.close(), done.set()), daemon=True).start()
        assert done.wait(2.0), "close() still waiting while the server streams"
    finally:
        finish()


def test_a_header_split_across_tcp_segments_is_reassembled():
    """TCP may deliver a message in pieces far apart: the first 20 bytes of the header, 50 ms
    of nothing, the rest.  The client keeps the piece (pyigtl dropped it on its 10 ms timeout
    and the stream lost its framing)."""
    first = pyigtl.TransformMessage(np.eye(4), device_name="MasterToTracker").pack()
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    second = _both(T)

    def serve(srv, stop):
        c, _ = srv.accept()
        c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        c.sendall(first)
        time.sleep(0.05)
        c.sendall(second[:20])
        time.sleep(0.05)
        c.sendall(second[20:])
        stop.wait(5)
        c.close()

    port, finish = _raw_server(serve)
    m = IgtlMaster("master", Igtl(host="127.0.0.1", port=port, max_age=10.0), connect_timeout=5)
    try:
        wait_until(
            lambda: abs(m.read().T_tracker_master[0, 3] - 1e-3) < 1e-9, what="the split pose"
        )
        assert m.stats.stream_errors == 0 and m.stats.connects == 1
    finally:
        m.close()
        finish()


def test_a_server_that_hangs_up_is_reconnected_without_spinning():
    accepted = []

    def serve(srv, stop):
        srv.settimeout(0.05)
        while not stop.is_set():
            try:
                c, _ = srv.accept()
            except TimeoutError:
                continue
            accepted.append(1)
            c.sendall(_both())
            time.sleep(0.02)
            c.close()

    port, finish = _raw_server(serve)
    m = IgtlMaster("master", Igtl(host="127.0.0.1", port=port, max_age=10.0), connect_timeout=5)
    try:
        t0 = time.process_time()
        time.sleep(0.5)
        assert time.process_time() - t0 < 0.25, "the client thread spins on a closed socket"
        assert len(accepted) >= 3 and m.stats.connects >= 3 and m.stats.stream_errors >= 2
    finally:
        m.close()
        finish()


def test_no_server_is_a_one_line_fault():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(DeviceFault, match=r"cannot connect to OpenIGTLink 127\.0\.0\.1:\d+ \(Conn"):
        IgtlMaster("master", Igtl(host="127.0.0.1", port=port), connect_timeout=0.1)


def test_a_server_without_the_master_transform_is_told_from_no_server():
    """PLUS up, but streaming other names: connecting worked, the name is what to check."""
    from i2snake.drivers.igtl import IgtlTransformEmulator

    emu = IgtlTransformEmulator({"ProbeToTracker": lambda: np.eye(4)}, rate=100.0)
    try:
        cfg = Igtl(host="127.0.0.1", port=emu.port)
        with pytest.raises(DeviceFault, match=r"connected to .*, but no MasterToTracker transform"):
            IgtlMaster("master", cfg, connect_timeout=0.5)
    finally:
        emu.close()


def test_rotation_angle_matches_the_construction(rng):
    for a in rng.uniform(0, math.pi, 20):
        assert rotation_angle(rot_x(a)) == pytest.approx(a, abs=1e-9)
    T = random_pose(rng)
    assert rotation_angle(T[:3, :3].T @ T[:3, :3]) == pytest.approx(0.0, abs=1e-7)


def test_device_names_longer_than_igtl_allows_are_config_errors():
    from i2snake.config.hardware import hardware_from_dict, load_hardware
    from i2snake.config.schema import to_dict
    from i2snake.errors import ConfigError

    d = to_dict(load_hardware())
    d["master"]["pose_device"] = "A" * 21
    with pytest.raises(ConfigError, match=r"master\.pose_device"):
        hardware_from_dict(d)
