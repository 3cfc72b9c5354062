"""``i2snake hw``: bus load and the emulated platform."""

from __future__ import annotations

import json
import time

import pytest
from click.testing import CliRunner
from i2snake.cli import main


@pytest.mark.parametrize("args", [["hw"], ["hw", "busload"], ["hw", "emulate"]])
def test_help(args):
    r = CliRunner().invoke(main, [*args, "--help"])
    assert r.exit_code == 0 and "Usage" in r.output


def test_busload_json_matches_the_frame_arithmetic():
    r = CliRunner().invoke(main, ["hw", "busload", "--json", "--heartbeat-period", "0"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    snake, inst = d["buses"]
    assert (snake["axes"], inst["axes"]) == (7, 12)  # the shipped hardware.yaml's layout
    assert snake["bits_per_cycle"] == 55 + 7 * (115 + 135)
    assert inst["load"] == pytest.approx((55 + 12 * 250) * 100 / 1e6)
    assert d["single_bus"]["bits_per_cycle"] == 55 + 19 * 250
    assert d["frame_bits_worst_case"] == {
        "sync_0B": 55,
        "heartbeat_1B": 65,
        "rpdo_6B": 115,
        "tpdo_8B": 135,
    }


def test_busload_table():
    r = CliRunner().invoke(main, ["hw", "busload"])  # not a terminal: no column cut short
    assert r.exit_code == 0 and "snake" in r.output and "%" in r.output
    assert "frames/cycle" in r.output and "single bus (all axes)" in r.output


def test_an_overloaded_bus_is_an_error_and_its_rate_never_negative():
    r = CliRunner().invoke(main, ["hw", "busload", "--heartbeat-period", "0.0001", "--json"])
    assert all(b["max_rate"] == 0.0 for b in json.loads(r.stdout)["buses"])  # was -2327 Hz
    r = CliRunner().invoke(main, ["hw", "busload", "--rate", "1000"])
    assert r.exit_code == 1 and "overloaded (load > 100 %): snake, instruments" in r.output
    r = CliRunner().invoke(main, ["hw", "busload", "--rate", "1000", "--json"])
    assert r.exit_code == 1 and json.loads(r.stdout)["buses"]  # the numbers, then the error
    r = CliRunner().invoke(main, ["hw", "busload", "--rate", "200"])  # only the what-if row
    assert r.exit_code == 0, r.output


@pytest.fixture
def patient_fri(monkeypatch):
    """hw emulate's links with the emulated scenario tests' margin (8, not 4): its FRI runs
    at the file's 1 ms in Python threads, and on a noisy 2-core host a burst of late answers
    drops the session's quality below GOOD (3 of 4 runs of the same code at one moment of
    this host, none at another).  The links' wiring and statistics are under test here; the
    quality drop and its hold have tests of their own."""
    import functools

    from i2snake.drivers import emulated

    monkeypatch.setattr(
        emulated,
        "start_emulated_platform",
        functools.partial(emulated.start_emulated_platform, timing_margin=8.0),
    )


def test_emulate_runs_and_stops_safely(patient_fri):
    r = CliRunner().invoke(main, ["hw", "emulate", "--duration", "1.2", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["faults"] == [] and d["fri"]["received"] > 100 and d["epos2"]["snake"]["feedback"] > 50
    # the links as they ran, taken before the stop: the OpenIGTLink client's refused reconnect
    # while the emulators closed read as a stream error of the run
    assert d["igtl"]["stream_errors"] == 0 and d["igtl"]["connect_error"] == "", d["igtl"]
    assert d["igtl"]["connects"] == 1


def test_bad_hardware_file_is_one_line(tmp_path):
    p = tmp_path / "hw.yaml"
    p.write_text("can_buses: {}\nsnake: {bus: x, master_id: 1, axes: []}\n")
    r = CliRunner().invoke(main, ["hw", "emulate", "--hardware", str(p), "--duration", "0.1"])
    assert r.exit_code == 1 and "snake.bus" in r.output and "Traceback" not in r.output


def test_an_fri_loss_that_keeps_the_quality_below_good_says_why_the_arm_never_starts():
    r = CliRunner().invoke(main, ["hw", "emulate", "--fri-loss", "0.5", "--duration", "1"])
    assert r.exit_code == 1
    err = [ln for ln in r.output.splitlines() if ln.startswith("Error:")]
    assert len(err) == 1 and "--fri-loss 0.5" in err[0] and "below GOOD" in err[0], r.output


def test_an_fri_session_that_dropped_is_a_fault_not_a_success(monkeypatch):
    # --fri-loss 0.15 ended in MONITORING_WAIT FAIR and printed "faults: none", exit 0
    import dataclasses

    from i2snake.drivers import emulated

    from i2snake.backends.base import ArmSession, LinkQuality

    real = emulated.start_emulated_platform

    def dropping(*a, **k):
        bs, stop = real(*a, **k)
        read = bs.arm.read
        t0 = time.monotonic()

        def later():  # the controller drops the session 0.5 s in
            s = read()
            if time.monotonic() - t0 < 0.5:
                return s
            return dataclasses.replace(
                s, session=ArmSession.MONITORING_WAIT, quality=LinkQuality.FAIR
            )

        bs.arm.read = later
        return bs, stop

    monkeypatch.setattr(emulated, "start_emulated_platform", dropping)
    r = CliRunner().invoke(main, ["hw", "emulate", "--duration", "1.2", "--json"])
    assert r.exit_code == 1, r.output
    (fault,) = json.loads(r.stdout)["faults"]
    assert fault.startswith("FRI session MONITORING_WAIT (quality FAIR) at the end"), fault


def test_hw_emulate_runs_the_daq_path_of_a_daq_hardware_file(tmp_path, patient_fri):
    """force_sensor.kind: daq: the emulated NI DAQ's samples, at its 8 kHz (the Net F/T box
    ran in its place, and 'netft' stats were reported for a sensor the file does not have)."""
    from i2snake.resources import assets_dir

    text = (assets_dir() / "config" / "hardware.yaml").read_text()
    hw = tmp_path / "hw.yaml"
    hw.write_text(text.replace("  kind: netft", "  kind: daq", 1))
    r = CliRunner().invoke(
        main, ["hw", "emulate", "--hardware", str(hw), "--duration", "1.0", "--json"]
    )
    d = json.loads(r.stdout)
    # the DAQ path is under test: an FRI session that lost its quality at a loaded moment of
    # the host (it did once in CI, with another job beside it) is a fault of its own, tested
    # on its own
    assert r.exit_code == (1 if d["faults"] else 0), r.output
    assert [f for f in d["faults"] if not f.startswith("FRI")] == [] and "netft" not in d
    # the samples the driver's block reads returned: the DAQ's rate (its own clock), none
    # lost between reads 20 ms apart (the queue holds 128 ms); a loaded host may drop a few
    read, dropped = d["daq"]["samples_read"], d["daq"]["dropped"]
    assert dropped < 0.05 * read, d["daq"]
    assert 7700 < d["rates_hz"]["daq_samples"] * (read + dropped) / read < 8300, d
    assert "NI DAQ (emulated gauges, 8000 Hz)" in r.stderr


def test_busload_of_the_shipped_hardware_file_is_the_shipped_layouts():
    """--hardware FILE takes the buses from the file; the shipped one is the options' layout
    at their defaults, computed by the other path (bus_load per assumed bus)."""
    from i2snake.resources import assets_dir

    hw = str(assets_dir() / "config" / "hardware.yaml")
    r = CliRunner().invoke(main, ["hw", "busload", "--hardware", hw, "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    flags = json.loads(CliRunner().invoke(main, ["hw", "busload", "--json"]).stdout)
    assert d["buses"] == flags["buses"] and d["total_bits_per_s"] == flags["total_bits_per_s"]
    assert "single_bus" not in d and d["hardware_file"] == hw


def test_busload_of_a_file_with_one_bus_and_mixed_rates(tmp_path):
    """Every group on one 500 kbit/s bus, the snake at 200 Hz (the SYNC), the instruments at
    50 Hz: each group's RxPDOs at its own rate, every TxPDO on the SYNC."""
    import dataclasses as dc

    import yaml
    from i2snake.drivers.busload import hardware_bus_loads

    from i2snake.config.hardware import load_hardware
    from i2snake.config.schema import to_dict

    hw = load_hardware()
    ids = iter(range(21, 40))  # the instruments' node ids, clear of the snake's on its bus
    instruments = {
        n: dc.replace(
            g,
            bus="snake",
            rate=50.0,
            master_id=100 + k,
            axes=tuple(dc.replace(a, node_id=next(ids)) for a in g.axes),
        )
        for k, (n, g) in enumerate(hw.instruments.items())
    }
    buses = {n: dc.replace(b, bitrate=500_000) for n, b in hw.can_buses.items()}
    hw = dc.replace(
        hw, can_buses=buses, snake=dc.replace(hw.snake, rate=200.0), instruments=instruments
    )
    p = tmp_path / "hw.yaml"
    p.write_text(yaml.safe_dump(to_dict(hw)))
    assert {g.bus for g in load_hardware(p).groups().values()} == {"snake"}
    loads = {b.name: b for b in hardware_bus_loads(load_hardware(p))}
    snake, unused = loads["snake"], loads["instruments"]
    # by hand: SYNC 55 b × 200/s; 7 × (TPDO 135 × 200 + RPDO 115 × 200); 12 × (135 × 200 +
    # 115 × 50); heartbeats of 65 b from 7 + 1 and 12 + 2 nodes every 10 ms
    hb = 22 * 65 / 0.01
    bits = 55 * 200 + 7 * (135 + 115) * 200 + 12 * (135 * 200 + 115 * 50) + hb
    assert snake.load == pytest.approx(bits / 500_000, rel=1e-12) and snake.axes == 19
    assert snake.rate == 200.0 and unused.axes == 0 and unused.load == 0.0
    # 100 % at the max rate, every group's rate scaled with the SYNC's, the heartbeats not
    assert (snake.max_rate / 200.0) * (bits - hb) + hb == pytest.approx(500_000, rel=1e-9)
    r = CliRunner().invoke(main, ["hw", "busload", "--hardware", str(p)])
    assert r.exit_code == 1, r.output
    assert "overloaded (load > 100 %): snake; lower a group's rate" in r.output


def test_busload_options_the_hardware_file_gives_are_refused_with_it():
    from i2snake.resources import assets_dir

    hw = str(assets_dir() / "config" / "hardware.yaml")
    r = CliRunner().invoke(main, ["hw", "busload", "--hardware", hw, "--rate", "200"])
    assert r.exit_code == 2 and "--rate: the hardware file gives these" in r.output
    r = CliRunner().invoke(main, ["hw", "busload", "--hardware", "nope.yaml"])
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 1 and len(lines) == 1 and "nope.yaml" in lines[0], r.output
