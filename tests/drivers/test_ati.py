"""ATI: Net F/T RDT codec and client against the loopback box; the .cal matrix and DAQ path."""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path

import numpy as np
import pytest
from i2snake.drivers import MissingDependency
from i2snake.drivers.ati import DaqForceSensor, NetFtEmulator, NetFtSensor, load_calibration, rdt
from i2snake.drivers.ati.netft import RESYNC_AFTER

from i2snake.backends.base import DeviceFault
from i2snake.config.hardware import NetFt, NiDaq
from i2snake.errors import ConfigError
from i2snake.resources import assets_dir
from i2snake.testing import check_backend

from .conftest import wait_until

CAL = assets_dir() / "calibration" / "ATI_synthetic_Mini40.cal"
CPF, CPT = 1_000_000.0, 500_000.0


def test_request_and_record_layout_big_endian():
    assert rdt.encode_request(rdt.Request(rdt.CMD_START_REALTIME, 0)) == bytes.fromhex(
        "1234000200000000"
    )
    assert rdt.decode_request(bytes.fromhex("1234004200000001")) == rdt.Request(
        rdt.CMD_SET_SOFTWARE_BIAS, 1
    )
    rec = rdt.Record(1, 2, 0, (1, -1, 2, -2, 3, -3))
    data = rdt.encode_record(rec)
    assert len(data) == 36 and data[12:16] == (1).to_bytes(4, "big") and data[16:20] == b"\xff" * 4
    assert rdt.decode_records(data + data) == [rec, rec]  # buffered mode: back-to-back records
    for bad in (b"", data[:-1], bytes(8)):
        with pytest.raises(rdt.MalformedPacket):
            rdt.decode_records(bad)
    with pytest.raises(rdt.MalformedPacket):
        rdt.decode_request(bytes.fromhex("4321000200000000"))
    # the fast paths (a buffered datagram written in place, read as tuples) are the same bytes
    buf = bytearray(2 * rdt.RECORD_SIZE)
    rdt.pack_record_into(buf, 0, 1, 2, 0, (1, -1, 2, -2, 3, -3))
    rdt.pack_record_into(buf, rdt.RECORD_SIZE, 2**32 + 5, 7, 9, (0,) * 6)  # (wraps)
    assert bytes(buf[: rdt.RECORD_SIZE]) == data
    assert list(rdt.iter_records(bytes(buf))) == [
        (1, 2, 0, 1, -1, 2, -2, 3, -3),
        (5, 7, 9) + (0,) * 6,
    ]
    for bad in (b"", data[:-1]):
        with pytest.raises(rdt.MalformedPacket):
            rdt.iter_records(bad)


def test_counts_to_newtons():
    f, t = rdt.Scale(CPF, CPT).to_wrench((1_500_000, 0, -2_000_000, 250_000, 0, 0))
    np.testing.assert_allclose(f, [1.5, 0, -2.0])
    np.testing.assert_allclose(t, [0.5, 0, 0])


@pytest.fixture
def box():
    emu = NetFtEmulator(counts_per_force=CPF, counts_per_torque=CPT)
    yield emu
    emu.close()


@pytest.fixture
def sensor(box):
    host, port = box.address
    cfg = NetFt(
        host=host,
        port=port,
        bind_host="127.0.0.1",
        counts_per_force=CPF,
        counts_per_torque=CPT,
        max_age=0.5,
        rdt_rate=box.rate,  # (the emulator's 1 kHz: a wrong rate is a fault, tested below)
    )
    s = NetFtSensor("ft", cfg)
    yield s
    s.close()


def test_passes_the_backend_contract(sensor, box):
    box.set_wrench([1.0, -2.0, 3.0], [0.1, 0.2, -0.3])
    check_backend(sensor, advance=lambda: time.sleep(0.01))


def test_wrench_in_si_units(sensor, box):
    box.set_wrench([1.0, -2.0, 30.0], [0.1, 0.2, -0.3])
    wait_until(
        lambda: np.allclose(sensor.read().force, [1.0, -2.0, 30.0], atol=1e-6), what="the load"
    )
    w = sensor.read()
    np.testing.assert_allclose(w.torque, [0.1, 0.2, -0.3], atol=1e-5)
    assert not w.saturated


def test_device_bias_zeroes_the_current_load(sensor, box):
    box.set_wrench([5.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    wait_until(lambda: sensor.read().force[0] > 4.9, what="the load")
    sensor.device_bias()
    wait_until(lambda: abs(sensor.read().force[0]) < 1e-6, what="the biased reading")
    box.set_wrench([6.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    wait_until(
        lambda: abs(sensor.read().force[0] - 1.0) < 1e-6, what="the load change after the bias"
    )


def test_sequence_gaps_are_counted(sensor, box):
    wait_until(lambda: sensor.stats.records > 5, what="records")
    box.drop(7)
    wait_until(lambda: sensor.stats.lost >= 7, what="the gap")
    assert sensor.stats.lost == 7


def test_malformed_datagrams_are_dropped_and_counted(sensor, box):
    wait_until(lambda: sensor.stats.records > 5, what="records")
    for data in (b"", b"\x00" * 35, b"x" * 37):
        box.send_raw(data)
    wait_until(lambda: sensor.stats.malformed == 3, what="3 malformed datagrams")
    n = sensor.stats.records
    wait_until(lambda: sensor.stats.records > n + 10, what="the stream to carry on")


@pytest.mark.parametrize(
    ("force", "status"), [([0.0, 0.0, 241.0], 0), ([0.0, 0.0, 0.0], 0x80010000)]
)
def test_saturation_and_device_errors_flag_the_wrench(sensor, box, force, status):
    box.set_wrench(force, [0.0, 0.0, 0.0])
    box.set_status(status)
    wait_until(lambda: sensor.read().saturated, what="the saturated flag")
    box.set_wrench([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    box.set_status(0)
    wait_until(lambda: not sensor.read().saturated, what="the flag to clear")


def test_silent_box_is_a_one_line_fault():
    emu = NetFtEmulator()
    host, port = emu.address
    emu.close()  # nobody answers
    with pytest.raises(DeviceFault, match="no RDT data"):
        NetFtSensor("ft", NetFt(host=host, port=port, bind_host="127.0.0.1"), start_timeout=0.2)


def test_stale_when_the_stream_stops(sensor, box):
    sensor.max_age = 0.05
    sensor.read()  # fresh while the box streams
    box.close()
    time.sleep(0.1)
    from i2snake.backends.base import StaleData

    with pytest.raises(StaleData):
        sensor.read()


def test_one_bogus_record_far_ahead_does_not_stop_the_stream(sensor, box):
    """A datagram from the box's address whose sequence is 2^31 - 2^16 ahead (and whose load
    is absurd): before, the thread took it and then dropped every real record as older."""
    box.set_wrench([1.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    wait_until(lambda: abs(sensor.read().force[0] - 1.0) < 1e-6, what="the load")
    counts = rdt.Scale(CPF, CPT).to_counts(np.array([0.0, 0.0, 200.0]), np.zeros(3))
    box.send_raw(rdt.encode_record(rdt.Record((box.seq + 0x7FFF0000) & 0xFFFFFFFF, 0, 0, counts)))
    wait_until(lambda: sensor.stats.out_of_order >= 1, what="the bogus record")
    n = sensor.stats.records
    wait_until(lambda: sensor.stats.records > n + 20, what="the real records after it")
    sensor.max_age = 0.05
    assert abs(sensor.read().force[0] - 1.0) < 1e-6 and sensor.stats.resyncs == 0


def test_a_box_whose_counter_restarts_is_followed(sensor, box):
    wait_until(lambda: sensor.stats.records > 20, what="records")
    box.seq = 0  # the box rebooted: its sequence starts again
    wait_until(lambda: sensor.stats.resyncs == 1, what="the resync")
    n = sensor.stats.records
    wait_until(lambda: sensor.stats.records > n + 20, what="records after the restart")
    assert sensor.stats.out_of_order == RESYNC_AFTER - 1 and sensor.stats.resyncs == 1


def test_a_host_name_is_resolved_to_the_address_datagrams_come_from(box):
    _, port = box.address
    cfg = NetFt(host="localhost", port=port, bind_host="127.0.0.1", counts_per_force=CPF)
    s = NetFtSensor("ft", cfg, start_timeout=1.0)
    try:
        assert s.stats.foreign == 0 and s.read() is not None
    finally:
        s.close()
    with pytest.raises(DeviceFault, match="cannot resolve host"):
        NetFtSensor("ft", NetFt(host="no-such-host.invalid", port=port, bind_host="127.0.0.1"))


# --- sample times from a stream's counter (no sockets: the arrivals are given) ------------------


def _clock_times(c, arrivals):
    """Feed ``c`` the arrivals ``(n_newest, t)``; the times of all samples, and the arrival
    after which ``c.fault`` was set (None: never)."""
    times, faulted, n0 = [], None, 0
    for i, (n, t) in enumerate(arrivals):
        c.arrival(n, t)
        times += [c.time(k) for k in range(n0, n + 1)]
        n0 = n + 1
        if faulted is None and c.fault is not None:
            faulted = i
    return np.array(times), faulted


def test_samples_that_arrive_late_or_together_keep_their_own_times():
    from i2snake.drivers._net import StreamClock

    rng = np.random.default_rng(3)
    c = StreamClock("dev", 8000.0, "x.rate")
    t0, T = 100.0, 1 / 8000
    arrivals = []
    for k in range(0, 4000, 8):  # datagrams of 8, 0.2-5 ms late (one in 20 on time)
        late = 0.0 if k % 160 == 0 else rng.uniform(2e-4, 5e-3)
        arrivals.append((k + 7, t0 + (k + 7) * T + 1e-4 + late))
    t, faulted = _clock_times(c, arrivals)
    # each at its true time plus the least delay (0.1 ms), give or take the anchor's creep
    # (1e-3 s/s) over the 20 ms between two arrivals that were on time
    err = t - t0 - np.arange(4000) * T - 1e-4
    assert np.all(err >= -1e-12) and err.max() < 21e-6
    assert np.all(np.diff(t) > 0) and faulted is None


def test_a_stall_keeps_the_times_true_and_is_not_taken_for_another_rate():
    """At the right rate, with jitter, a 100 ppm clock difference and two stalls (0.6 s in
    which nothing arrives, then everything at once): every sample keeps its true time within
    the jitter, however late it came, and the rate check stays quiet."""
    from i2snake.drivers._net import StreamClock

    rng = np.random.default_rng(4)
    rate = 7000.0
    c = StreamClock("dev", rate, "x.rate")
    n = np.arange(6, 7 * 10000, 7)  # the newest sample of each datagram of 7 (10 s)
    true = 3.0 + n * (1 + 1e-4) / rate  # when the device took it (its clock: 100 ppm slow)
    t_arr = true + 2e-4 + rng.exponential(3e-4, true.size)
    for a, b in ((2.0, 2.6), (6.1, 6.7)):  # stalls: held back to their end
        held = (t_arr > a) & (t_arr < b)
        t_arr[held] = b + np.linspace(0, 1e-4, held.sum())
    t, faulted = _clock_times(c, list(zip(n.tolist(), t_arr.tolist(), strict=True)))
    newest = t[6::7]
    assert faulted is None
    assert np.all(np.diff(t) > 0)
    # never after its arrival, once an arrival with little delay anchored the times (the
    # first ones may be put just after a time the first arrival's delay made too late)
    assert np.all(newest[100:] <= t_arr[100:] + 1e-12)
    assert np.abs(newest - true).max() < 3e-3  # (the late ones: still their own times)


@pytest.mark.parametrize("actual", [1000.0, 7950.0, 8050.0, 64000.0])
def test_a_stream_at_another_rate_is_a_fault_that_names_the_rate(actual):
    """Told 8 kHz, the device really samples at ``actual`` (slower: its samples look ever
    older; faster: they crowd): within 2.5 s the clock says so, with the rate measured."""
    from i2snake.drivers._net import StreamClock

    c = StreamClock("dev", 8000.0, "x.rate")
    rng = np.random.default_rng(5)
    n = np.arange(0, int(actual * 3), max(int(actual / 1000), 1))  # ~1 kHz of arrivals
    t_arr = 10.0 + n / actual + 1e-4 + rng.exponential(2e-4, n.size)
    t, faulted = _clock_times(c, list(zip(n.tolist(), t_arr.tolist(), strict=True)))
    assert faulted is not None and t_arr[faulted] - t_arr[0] < 2.5
    measured = float(c.fault.split(" Hz")[0].rsplit(" ", 1)[1])
    assert measured == pytest.approx(actual, rel=1e-3)
    assert "x.rate" in c.fault
    behind = float(c.fault.split(" by ")[1].split(" ms")[0]) / 1e3 * (1 if actual < 8000 else -1)
    assert behind == pytest.approx(1 - actual / 8000, rel=0.01)
    assert np.all(np.diff(t) > 0)
    c.restart()  # a new stream: its own origin, the times still increasing
    c.arrival(0, t_arr[-1] + 0.5)
    assert t[-1] < c.time(0) <= t_arr[-1] + 0.5


# --- the 8 kHz stream: every record, in order, timed by its sequence number ----------------------


def _stream(rate, buffer, **cfg):
    from i2snake.backends._checks import warm_up

    warm_up()  # (as the runtime does before its devices start: loading it holds every thread)
    box = NetFtEmulator(counts_per_force=CPF, counts_per_torque=CPT, rate=rate, buffer=buffer)
    host, port = box.address
    kw = dict(max_age=0.5) | cfg
    nf = NetFt(
        host=host,
        port=port,
        bind_host="127.0.0.1",
        counts_per_force=CPF,
        counts_per_torque=CPT,
        rdt_rate=rate,
        rdt_buffer=buffer,
        **kw,
    )
    return box, NetFtSensor("ft", nf)


def _collect(sensor, box, records, timeout=20.0):
    """Block reads every ~1 ms (a control loop's) until the box has sent ``records`` more;
    the first block is what came before."""
    blocks = [sensor.read_block(4096)]
    sent0 = box.sent
    end = time.monotonic() + timeout
    while box.sent - sent0 < records:
        assert time.monotonic() < end, f"the box sent {box.sent - sent0} records in {timeout} s"
        blocks.append(sensor.read_block(4096))
        time.sleep(0.001)
    time.sleep(0.05)  # the last ones in flight
    blocks.append(sensor.read_block(4096))
    return blocks


@pytest.mark.parametrize(
    ("buffer", "mode"), [(1, "real-time: a datagram per record"), (8, "buffered: 8 per datagram")]
)
def test_every_record_of_an_8_khz_stream_reaches_the_block_reads_in_order(buffer, mode):
    """About 0.5 s at 8 kHz over a real loopback socket (4000 records): the block reads get at
    least 95 % of the records the box sent (the rest counted as lost on the way, by the
    sequence numbers, or dropped from the queue), each once, in order, a whole number of
    record periods apart."""
    box, sensor = _stream(8000.0, buffer)
    try:
        sensor.read_block(4096)
        sent0 = box.sent
        blocks = _collect(sensor, box, 4000)[1:]
        sent = box.sent - sent0
    finally:
        sensor.close()
        box.close()
    t = np.concatenate([b.t for b in blocks])
    periods = np.diff(t) * 8000.0  # record periods from each record received to the next
    assert np.all(periods > 0), "a record twice or out of order"
    whole = np.abs(periods - np.round(periods)) < 0.05  # (the times' anchor moves by µs)
    assert whole.mean() > 0.98, "records are not timed by their sequence numbers"
    got = len(t)
    lost, dropped = sum(b.lost for b in blocks), sum(b.dropped for b in blocks)
    assert got >= 0.95 * (got + lost + dropped), (
        f"{mode}: {got} got, {lost} lost, {dropped} dropped"
    )
    assert got >= 0.95 * sent, f"{mode}: {got} of {sent} sent ({box.skipped} skipped)"
    assert sensor.stats.out_of_order == 0
    print(f"{mode}: {got} of {sent} records sent, {lost} lost, {dropped} dropped")


def test_records_that_arrive_together_keep_the_spacing_of_their_sequence():
    """Buffered streaming delivers 8 records at a time, 1 ms apart: stamped with their
    receive time they would share one time; stamped by sequence they are 125 µs apart."""
    box, sensor = _stream(8000.0, 8)
    try:
        blocks = _collect(sensor, box, 800)[1:]
    finally:
        sensor.close()
        box.close()
    dt = np.diff(np.concatenate([b.t for b in blocks]))
    exact = np.abs(dt - 1 / 8000) < 1e-9
    assert exact.mean() >= 0.85, np.round(dt * 1e6, 1)  # 7 of 8 exactly (within a datagram)
    assert np.all(dt > 0) and np.mean(np.abs(dt - 1 / 8000) < 6e-6) > 0.98


def test_lost_records_are_counted_in_the_block_and_leave_a_gap_in_time():
    box, sensor = _stream(2000.0, 1)
    try:
        wait_until(lambda: sensor.stats.records > 100, what="records")
        before = sensor.read_block(4096)
        box.drop(7)
        wait_until(lambda: sensor.stats.lost >= 7, what="the gap")
        time.sleep(0.01)
        b = sensor.read_block(4096)
    finally:
        sensor.close()
        box.close()
    assert b.lost == 7 and b.dropped == 0 and before.lost == 0
    periods = np.diff(np.r_[before.t[-1], b.t]) * 2000.0
    assert np.sum(np.abs(periods - 8.0) < 0.01) == 1  # the 7 lost: one gap of 8 periods


def test_the_queue_drops_the_oldest_beyond_its_bound_and_counts_them():
    from i2snake.drivers.ati.netft import QUEUE_RECORDS

    box, sensor = _stream(8000.0, 8)
    try:
        sensor.read_block(4096)
        n0 = sensor.stats.records
        wait_until(lambda: sensor.stats.records - n0 > QUEUE_RECORDS + 200, what="a full queue")
        b = sensor.read_block(4096)
        small = sensor.read_block(4)
    finally:
        sensor.close()
        box.close()
    assert len(b) == QUEUE_RECORDS and b.dropped >= 200
    assert np.all(np.diff(b.t) > 0) and b.t[-1] <= time.monotonic()
    assert len(small) <= 4 and sensor.stats.dropped == b.dropped + small.dropped


def test_records_that_arrive_late_keep_their_times_and_a_long_stall_is_stale():
    """The box (or the network) stalls for 30 ms, then the backlog comes at once: the
    records keep their sequence times — old ones — and the stream goes on from them; a
    stall longer than max_age makes the block read stale, as it should."""
    # (buffered: a burst of 240 one-record datagrams can overflow the socket's receive buffer)
    box, sensor = _stream(8000.0, 8, max_age=0.02)
    try:
        blocks = _collect(sensor, box, 200)
        box.stall(0.03)
        time.sleep(0.025)
        from i2snake.backends.base import StaleData

        with pytest.raises(StaleData):
            sensor.read_block(4096)  # nothing for 25 ms: stale
        time.sleep(0.015)  # the stall is over: the backlog has come
        blocks += _collect(sensor, box, 800)
    finally:
        sensor.close()
        box.close()
    t = np.concatenate([b.t for b in blocks])
    periods = np.diff(t) * 8000.0
    assert np.all(periods > 0) and np.mean(np.abs(periods - np.round(periods)) < 0.05) > 0.98
    assert sensor._clock.fault is None and sensor.stats.lost == 0


def test_a_wrong_rdt_rate_is_a_fault_that_names_the_setting():
    """The box streams at 1 kHz, the driver is told 8 kHz: the record times would fall behind
    real time by 7/8 s per second; within a few seconds every read raises a fault that gives
    the rate measured and names netft.rdt_rate."""
    box = NetFtEmulator(counts_per_force=CPF, counts_per_torque=CPT, rate=1000.0)
    host, port = box.address
    nf = NetFt(host=host, port=port, bind_host="127.0.0.1", max_age=10.0, rdt_rate=8000.0)
    sensor = NetFtSensor("ft", nf)
    try:
        wait_until(lambda: sensor._clock.fault is not None, timeout=10.0, what="the rate fault")
        for read in (sensor.read, lambda: sensor.read_block(64)):
            with pytest.raises(DeviceFault, match=r"Hz, not the 8000 Hz of netft.rdt_rate") as e:
                read()
            measured = float(str(e.value).split(" Hz")[0].rsplit(" ", 1)[1])
            assert measured == pytest.approx(1000.0, rel=0.01)
            assert "fall behind by 8" in str(e.value)  # (7/8 s per second)
    finally:
        sensor.close()
        box.close()


# --- the .cal file and the DAQ path --------------------------------------------------------------
def test_calibration_file_parses_user_axis_rows():
    cal = load_calibration(CAL)
    assert (cal.serial, cal.body_style, cal.part_number, cal.gauges) == (
        "FT-SYNTH-0001",
        "Mini40",
        "SI-80-4",
        6,
    )
    np.testing.assert_allclose(cal.max, [80, 80, 240, 4, 4, 4])
    # the Axis rows divided by their scale give the same matrix (BasicTransform is zero)
    import xml.etree.ElementTree as ET

    c = ET.parse(CAL).getroot().find("Calibration")
    basic = np.array(
        [
            [float(v) / float(e.get("scale")) for v in e.get("values").split()]
            for e in c.findall("Axis")
        ]
    )
    np.testing.assert_allclose(basic, cal.matrix, atol=1e-5)


def test_voltages_to_wrench_with_bias(rng):
    cal = load_calibration(CAL)
    bias = rng.uniform(-0.5, 0.5, 6)
    for _ in range(10):
        w = rng.uniform(-1, 1, 6) * cal.max * 0.5
        v = bias + np.linalg.solve(cal.matrix, w)  # the voltages this load would produce
        f, t = cal.convert(v, bias)
        np.testing.assert_allclose(np.concatenate([f, t]), w, atol=1e-9)


def test_units_of_the_file_are_converted(tmp_path):
    text = (
        CAL.read_text()
        .replace('ForceUnits="N"', 'ForceUnits="lbf"')
        .replace('TorqueUnits="N-m"', 'TorqueUnits="N-mm"')
    )
    p = tmp_path / "lbf.cal"
    p.write_text(text)
    a, b = load_calibration(CAL), load_calibration(p)
    np.testing.assert_allclose(b.matrix[:3], a.matrix[:3] * 4.4482216152605)
    np.testing.assert_allclose(b.matrix[3:], a.matrix[3:] * 1e-3)


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (lambda s: s.replace('<UserAxis Name="Tz"', '<UserAxis Name="Qz"'), "Tz row"),
        (lambda s: s.replace('ForceUnits="N"', 'ForceUnits="furlong"'), "ForceUnits"),
        (
            lambda s: s.replace("<FTSensor", "<Sensor").replace("</FTSensor>", "</Sensor>"),
            "FTSensor",
        ),
        (lambda s: s[: len(s) // 2], "invalid XML"),
    ],
)
def test_bad_calibration_files_are_one_line_errors(tmp_path, edit, key):
    p = tmp_path / "bad.cal"
    p.write_text(edit(CAL.read_text()))
    with pytest.raises(ConfigError, match=key) as e:
        load_calibration(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


class SyntheticVoltages:
    """Gauge voltages of a known load (a recording stand-in)."""

    def __init__(self, cal, bias):
        self.cal, self.bias, self.load = cal, bias, np.zeros(6)
        self.closed = False

    def read(self):
        return time.monotonic(), self.bias + np.linalg.solve(self.cal.matrix, self.load)

    def close(self):
        self.closed = True


def test_daq_sensor_contract_bias_and_saturation(rng):
    cal = load_calibration(CAL)
    src = SyntheticVoltages(cal, rng.uniform(-0.3, 0.3, 6))
    s = DaqForceSensor("daq", cal, src, NiDaq(max_age=1.0))
    np.testing.assert_allclose(s.bias_gauges(5), src.bias)
    src.load = np.array([1.0, 2.0, -3.0, 0.1, -0.2, 0.05])
    w = s.read()
    np.testing.assert_allclose(w.vector, src.load, atol=1e-9)
    assert not w.saturated
    src.load = np.array([0.0, 0.0, 250.0, 0.0, 0.0, 0.0])  # beyond the 240 N rating
    assert s.read().saturated
    src.load = np.zeros(6)
    check_backend(s)
    assert src.closed


def _fake_nidaqmx(monkeypatch, chunks):
    """A stand-in nidaqmx whose task delivers ``chunks`` (lists of per-channel sample lists),
    one per read, then nothing."""
    import sys
    import types

    class Task:
        def __init__(self):
            self.reads = 0
            self.ai_channels = self.timing = self

        def add_ai_voltage_chan(self, *a, **k):
            pass

        def cfg_samp_clk_timing(self, rate, **k):
            self.samp_clk_rate = 80e6 / round(80e6 / rate)  # (an 80 MHz timebase's divider)

        def start(self):
            pass

        def close(self):
            pass

        def read(self, number_of_samples_per_channel):
            self.reads += 1
            return chunks.pop(0) if chunks else [[] for _ in range(6)]

    constants = types.SimpleNamespace(
        AcquisitionType=types.SimpleNamespace(CONTINUOUS=1),
        TerminalConfiguration=types.SimpleNamespace(RSE=1, NRSE=2, DIFF=3),
        READ_ALL_AVAILABLE=-1,
    )
    monkeypatch.setitem(sys.modules, "nidaqmx", types.SimpleNamespace(Task=Task))
    monkeypatch.setitem(sys.modules, "nidaqmx.constants", constants)


def test_daq_blocks_are_every_sample_spaced_by_the_sample_clock(monkeypatch, rng):
    """The task delivers 8, then 8, then nothing, then 16 samples: the block reads return all
    32, in order, 1/rate apart (the sample clock), converted with the bias removed."""
    from i2snake.drivers.ati.daq import NiDaqVoltageSource

    cal = load_calibration(CAL)
    bias = rng.uniform(-0.2, 0.2, 6)
    loads = rng.uniform(-1, 1, (32, 6)) * cal.max * 0.3
    volts = bias + np.linalg.solve(cal.matrix, loads.T).T  # (32, 6) gauge voltages
    chunks = [volts[a:b].T.tolist() for a, b in ((0, 8), (8, 16), (16, 16), (16, 32))]
    _fake_nidaqmx(monkeypatch, chunks)
    import types

    from i2snake.drivers.ati import daq

    # the host clock at each read: a chunk arrives 0.3 ms after its newest sample was taken
    now = [0.0]
    monkeypatch.setattr(daq, "time", types.SimpleNamespace(monotonic=lambda: now[0]))
    cfg = NiDaq(rate=8000.0, max_age=1.0)
    s = DaqForceSensor("daq", cal, NiDaqVoltageSource(cfg), cfg)
    s.gauge_bias = bias
    blocks = []
    for now[0] in (5.0 + 8 / 8000 + 3e-4, 5.0 + 16 / 8000 + 3e-4, 5.0025, 5.0043):
        blocks.append(s.read_block(64))
    assert [len(b) for b in blocks] == [8, 8, 0, 16] and all(b.complete for b in blocks)
    t = np.concatenate([b.t for b in blocks])  # taken at 5 s + (k + 1)/rate, 0.3 ms delay
    np.testing.assert_allclose(t, 5.0 + np.arange(1, 33) / 8000 + 3e-4, rtol=0, atol=2e-6)
    np.testing.assert_allclose(np.diff(t), 1 / 8000, rtol=0, atol=2e-6)
    np.testing.assert_allclose(np.vstack([b.wrench for b in blocks]), loads, atol=1e-9)
    assert not any(b.saturated.any() for b in blocks)
    assert s.read().t == t[-1]  # read(): the newest, not consumed by the blocks


def test_daq_samples_are_spaced_by_the_rate_the_device_made(monkeypatch):
    """DAQmx coerces 7 kHz to the 80 MHz timebase over 11429: 6999.74 Hz.  The sample times
    follow the clock the device runs, not the rate asked for (69 µs apart after 13 000
    samples, 1.9 s)."""
    from i2snake.drivers.ati.daq import NiDaqVoltageSource

    chunks = [[[0.0] * 100 for _ in range(6)] for _ in range(130)]
    _fake_nidaqmx(monkeypatch, chunks)
    import types

    from i2snake.drivers.ati import daq

    now = [0.0]
    monkeypatch.setattr(daq, "time", types.SimpleNamespace(monotonic=lambda: now[0]))
    src = NiDaqVoltageSource(NiDaq(rate=7000.0, max_age=1.0))
    made = 80e6 / 11429
    assert src.rate == made != 7000.0
    t = []
    for k in range(130):  # each chunk of 100 read 0.2 ms after its newest sample
        now[0] = 1.0 + (100 * k + 99) / made + 2e-4
        t.append(src.read_block(1000)[0].copy())
    t = np.concatenate(t)
    np.testing.assert_allclose(np.diff(t), 1 / made, rtol=1e-9)
    assert src._clock.fault is None


def test_daq_without_a_block_source_gives_its_newest_sample(rng):
    cal = load_calibration(CAL)
    s = DaqForceSensor("daq", cal, SyntheticVoltages(cal, np.zeros(6)), NiDaq(max_age=1.0))
    b = s.read_block(64)
    assert len(b) == 1 and not b.complete


def test_daq_acquisition_that_stops_delivering_goes_stale(monkeypatch):
    """A stand-in nidaqmx whose task delivers 5 samples once and then nothing: the NI source
    must keep the last sample's arrival time, not stamp it anew at every read."""
    from i2snake.drivers.ati.daq import NiDaqVoltageSource

    from i2snake.backends.base import StaleData

    _fake_nidaqmx(monkeypatch, [[[0.1] * 5 for _ in range(6)]])
    cfg = NiDaq(max_age=0.02)
    s = DaqForceSensor("daq", load_calibration(CAL), NiDaqVoltageSource(cfg), cfg)
    s.read()
    time.sleep(0.1)
    with pytest.raises(StaleData):
        s.read()


def test_daq_rail_voltage_is_saturation():
    cal = load_calibration(CAL)

    class Rail:
        def read(self):
            return time.monotonic(), np.array([0.0, 9.99, 0.0, 0.0, 0.0, 0.0])

        def close(self):
            pass

    assert DaqForceSensor("daq", cal, Rail(), NiDaq(voltage_range=10.0)).read().saturated


@pytest.mark.skipif(importlib.util.find_spec("nidaqmx") is not None, reason="nidaqmx is installed")
def test_missing_nidaqmx_names_the_extra():
    with pytest.raises(MissingDependency, match=r"pip install 'i2snake\[daq\]'"):
        DaqForceSensor("daq", load_calibration(CAL), None, NiDaq())


def test_shipped_calibration_is_marked_synthetic():
    assert "SYNTHETIC" in Path(CAL).read_text()


# --- the emulator in its own process (what the emulated platform runs) ---------------------------


def test_the_emulator_process_streams_the_load_it_is_given_and_its_faults():
    from i2snake.drivers.ati.emulator_process import NetFtEmulatorProcess

    from i2snake.backends.base import StaleData

    box = NetFtEmulatorProcess(counts_per_force=CPF, counts_per_torque=CPT, rate=7000.0, buffer=7)
    host, port = box.address
    nf = NetFt(
        host=host,
        port=port,
        bind_host="127.0.0.1",
        counts_per_force=CPF,
        counts_per_torque=CPT,
        rdt_rate=7000.0,
        rdt_buffer=7,
        max_age=0.05,
    )
    sensor = NetFtSensor("ft", nf)
    try:
        for f in ([1.0, -2.0, 3.0], [0.5, 0.25, -4.0]):  # each load reaches the records
            box.set_wrench(f, [0.1, 0.2, -0.3])
            wait_until(lambda f=f: np.allclose(sensor.read().force, f), what=f"force {f}")
        np.testing.assert_allclose(sensor.read().torque, [0.1, 0.2, -0.3])
        box.set_status(0x8000_0000)
        wait_until(lambda: sensor.read().saturated, what="the status word")
        box.set_status(0)
        box.stall(0.5)
        time.sleep(0.15)
        with pytest.raises(StaleData):
            sensor.read()
        c = box.counters()
        assert c["requests"] == 1 and c["sent"] > 0 and c["datagrams"] * 7 >= c["sent"] - 7
    finally:
        sensor.close()
        box.close()
        box.close()  # idempotent
    assert box._proc.poll() is not None  # the child has exited
    with pytest.raises(DeviceFault, match="closed"):
        box.stall(0.1)


def test_an_emulator_process_that_cannot_start_says_why():
    from i2snake.drivers.ati.emulator_process import NetFtEmulatorProcess

    with pytest.raises(DeviceFault, match=r"did not start: InvalidInput: .*rate must be > 0"):
        NetFtEmulatorProcess(rate=-1.0)


def test_the_emulator_process_ends_with_its_parent_and_leaves_no_file(tmp_path):
    """A parent killed outright (no close): the child sees its stdin end and exits, and the
    shared load file is already gone from disk."""
    import os
    import subprocess
    import sys

    code = (
        "import os, signal\n"
        "from i2snake.drivers.ati.emulator_process import NetFtEmulatorProcess\n"
        "e = NetFtEmulatorProcess(rate=1000.0)\n"
        "print(e._proc.pid, e._path, flush=True)\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    # (outside the checkout: from its root the source tree would shadow the installed package)
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60
    )
    pid, path = out.stdout.split()
    assert not Path(path).exists()

    def gone() -> bool:
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            return True
        return Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"  # (a zombie: ended)

    wait_until(gone, timeout=20.0, what="the orphaned emulator to exit")
    assert "Traceback" not in out.stderr


def test_ctrl_c_at_the_terminal_leaves_the_emulator_process_to_its_parent():
    """Ctrl-C reaches the whole foreground process group: the child died of it, printing a
    traceback over the parent's safe stop.  It is the parent's to stop."""
    import os
    import signal

    from i2snake.drivers.ati.emulator_process import NetFtEmulatorProcess

    box = NetFtEmulatorProcess(rate=1000.0)
    try:
        os.kill(box._proc.pid, signal.SIGINT)
        time.sleep(0.3)
        assert box._proc.poll() is None  # still running
        assert set(box.counters()) == {"sent", "datagrams", "skipped", "requests", "malformed"}
    finally:
        box.close()
    assert box._proc.poll() == 0  # then stopped by its parent, cleanly


def test_an_emulator_process_stopped_while_it_starts_leaves_nothing_behind(monkeypatch):
    """Ctrl-C while the child starts: the child is ended and the load file removed (a file in
    the temporary folder was left by an interrupted start)."""
    from i2snake.drivers.ati import emulator_process as ep

    made = []
    popen = ep.subprocess.Popen
    monkeypatch.setattr(
        ep.subprocess, "Popen", lambda *a, **k: made.append(popen(*a, **k)) or made[-1]
    )

    def interrupted(self, timeout):
        raise KeyboardInterrupt

    monkeypatch.setattr(ep.NetFtEmulatorProcess, "_answer", interrupted)
    with pytest.raises(KeyboardInterrupt):
        ep.NetFtEmulatorProcess(rate=1000.0)
    (proc,) = made
    assert proc.poll() is not None  # ended and reaped
    path = Path(proc.args[-1])
    assert path.name.startswith("i2snake-netft-") and not path.exists()
