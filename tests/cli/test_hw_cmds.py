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


def test_emulate_runs_and_stops_safely():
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


def test_hw_emulate_runs_the_daq_path_of_a_daq_hardware_file(tmp_path):
    """force_sensor.kind: daq: the emulated NI DAQ's samples, at its 8 kHz (the Net F/T box
    ran in its place, and 'netft' stats were reported for a sensor the file does not have)."""
    from i2snake.resources import assets_dir

    text = (assets_dir() / "config" / "hardware.yaml").read_text()
    hw = tmp_path / "hw.yaml"
    hw.write_text(text.replace("  kind: netft", "  kind: daq", 1))
    r = CliRunner().invoke(
        main, ["hw", "emulate", "--hardware", str(hw), "--duration", "1.0", "--json"]
    )
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["faults"] == [] and "netft" not in d and d["daq"]["samples"] > 0
    # the samples come from the DAQ's own clock: its rate, whoever reads them when
    assert 7800 < d["rates_hz"]["daq_samples"] < 8200, d["rates_hz"]
    assert "NI DAQ (emulated gauges, 8000 Hz)" in r.stderr
