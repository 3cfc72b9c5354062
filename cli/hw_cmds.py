"""``i2snake hw …``: the real hardware — CAN bus load, and the emulated platform."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click
from i2snake.cli._common import FiniteFloatRange, echo_json, run_guarded

HW_CONFIG_OPTION = click.option(
    "--hardware",
    "hardware_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Hardware YAML (default: the shipped assets/config/hardware.yaml).",
)


@click.group()
def hw() -> None:
    """Real hardware: EPOS2 over CANopen, iiwa over FRI, ATI F/T, EM master, pedals."""


def _frame_bits() -> dict[str, int]:
    """Worst-case bits of each frame of the streaming scheme (both busload documents)."""
    from i2snake.drivers.busload import (
        HEARTBEAT_BYTES,
        RPDO_BYTES,
        SYNC_BYTES,
        TPDO_BYTES,
        frame_bits,
    )

    return {
        f"sync_{SYNC_BYTES}B": frame_bits(SYNC_BYTES),
        f"heartbeat_{HEARTBEAT_BYTES}B": frame_bits(HEARTBEAT_BYTES),
        f"rpdo_{RPDO_BYTES}B": frame_bits(RPDO_BYTES),
        f"tpdo_{TPDO_BYTES}B": frame_bits(TPDO_BYTES),
    }


def busload_report(
    snake_axes: int, instrument_axes: int, rate: float, bitrate: float, heartbeat_period: float
) -> dict:
    """The ``i2snake hw busload --json`` document."""
    from i2snake.drivers.busload import bus_load

    buses = [
        bus_load(
            "snake", snake_axes, rate=rate, bitrate=bitrate, heartbeat_period=heartbeat_period
        ),
        bus_load(
            "instruments",
            instrument_axes,
            rate=rate,
            bitrate=bitrate,
            heartbeat_period=heartbeat_period,
            masters=2,
        ),
    ]
    single = bus_load(
        "single bus (all axes)",
        snake_axes + instrument_axes,
        rate=rate,
        bitrate=bitrate,
        heartbeat_period=heartbeat_period,
        masters=3,
    )
    total_bits = sum(b.bits_per_cycle * b.rate + b.heartbeat_bits_per_s for b in buses)
    return {
        "rate_hz": rate,
        "bitrate_bps": bitrate,
        "frame_bits_worst_case": _frame_bits(),
        "buses": [b.__dict__ for b in buses],
        "single_bus": single.__dict__,
        "total_bits_per_s": total_bits,
    }


def hardware_busload_report(path: Path) -> dict:
    """The ``i2snake hw busload --hardware FILE --json`` document: the file's own buses."""
    from i2snake.drivers.busload import hardware_bus_loads

    from i2snake.config.hardware import load_hardware

    buses = hardware_bus_loads(load_hardware(path))
    return {
        "hardware_file": str(path),
        "frame_bits_worst_case": _frame_bits(),
        "buses": [b.__dict__ for b in buses],
        "total_bits_per_s": sum(b.load * b.bitrate for b in buses),
    }


@hw.command()
@click.option("--snake-axes", type=click.IntRange(0, 127), default=7, show_default=True)
@click.option(
    "--instrument-axes",
    type=click.IntRange(0, 127),
    default=12,
    show_default=True,
    help="2 × (5 hinges + grasper), as in the shipped hardware.yaml (10: hinges only).",
)
@click.option(
    "--rate",
    type=FiniteFloatRange(min=1.0),
    default=100.0,
    show_default=True,
    help="Cycle rate [Hz].",
)
@click.option(
    "--bitrate",
    type=FiniteFloatRange(min=10_000),
    default=1_000_000.0,
    show_default=True,
    help="[bit/s]",
)
@click.option(
    "--heartbeat-period",
    type=FiniteFloatRange(min=0.0),
    default=0.010,
    show_default=True,
    help="Heartbeat period of drives and driver [s] (0: none).",
)
@click.option(
    "--hardware",
    "hardware_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Take the buses, their bit rates and every group's axes, rate and heartbeat period "
    "from this hardware YAML instead of the options above (which are then refused).",
)
@click.option("--json", "as_json", is_flag=True, help="Print JSON only.")
@click.pass_context
@run_guarded
def busload(
    ctx, snake_axes, instrument_axes, rate, bitrate, heartbeat_period, hardware_path, as_json
) -> None:
    """Worst-case CAN bus load of the EPOS2 streaming scheme, per bus.

    Per cycle: one SYNC, and per axis one RxPDO (controlword + set-point, 6 B) and one TxPDO
    (statusword + position + current, 8 B), with worst-case bit stuffing; plus heartbeats.
    Without --hardware: the shipped layout (the snake on one bus, both instruments on
    another) at the options' numbers, and a what-if row of every axis on one bus.

    \b
    Examples:
      i2snake hw busload --rate 200
      i2snake hw busload --hardware lab/hardware.yaml --json
    """
    if hardware_path is not None:
        from click.core import ParameterSource

        given = [
            f"--{name.replace('_', '-')}"
            for name in ("snake_axes", "instrument_axes", "rate", "bitrate", "heartbeat_period")
            if ctx.get_parameter_source(name) is not ParameterSource.DEFAULT
        ]
        if given:
            raise click.UsageError(
                f"{', '.join(given)}: the hardware file gives these (its groups' axes, rate "
                "and heartbeat_period, its can_buses' bitrate); leave them out with --hardware"
            )
        r = hardware_busload_report(hardware_path)
    else:
        r = busload_report(snake_axes, instrument_axes, rate, bitrate, heartbeat_period)
    # the layout's own buses (the single-bus row is a what-if)
    over = [b["name"] for b in r["buses"] if b["load"] > 1.0]
    if as_json:
        echo_json(r)
        if over:
            raise click.ClickException(f"overloaded (load > 100 %): {', '.join(over)}")
        return
    from rich.console import Console
    from rich.table import Table

    fb = r["frame_bits_worst_case"]
    from_file = hardware_path is not None
    t = Table(
        title=f"CAN bus load of {hardware_path} (worst-case stuffing)"
        if from_file
        else f"CAN bus load at {rate:g} Hz, {bitrate / 1e6:g} Mbit/s (worst-case stuffing)"
    )
    cols = ["bus", "axes", "frames/cycle", "bits/cycle", "heartbeat bit/s", "load"]
    cols += ["busy/cycle", "max rate"]
    if from_file:
        cols[2:2] = ["SYNC rate", "bit rate"]
    for col in cols:
        t.add_column(col, justify="right" if col != "bus" else "left")
    rows = r["buses"] if from_file else [*r["buses"], r["single_bus"]]
    for b in rows:
        extra = [f"{b['rate']:g} Hz", f"{b['bitrate'] / 1e3:g} kbit/s"] if from_file else []
        t.add_row(
            b["name"],
            str(b["axes"]),
            *extra,
            str(b["frames_per_cycle"]),
            str(b["bits_per_cycle"]),
            f"{b['heartbeat_bits_per_s']:.0f}",
            f"{100 * b['load']:.1f} %",
            f"{b['cycle_time'] * 1e3:.2f} ms",
            f"{b['max_rate']:.0f} Hz",
        )
    c = Console(
        width=None if sys.stdout.isatty() else 200, markup=False
    )  # piped: never cut the columns
    c.print(t)
    c.print("frame bits: " + ", ".join(f"{k} = {v}" for k, v in fb.items()))
    where = "the file's buses" if from_file else "the per-subsystem buses"
    c.print(f"total over {where}: {r['total_bits_per_s'] / 1e3:.1f} kbit/s")
    if over:
        fix = (
            "lower a group's rate or lengthen its heartbeat_period, raise the bus's bitrate, "
            "or move a group to a bus of its own"
            if from_file
            else "lower --rate or the heartbeat rate, or raise --bitrate"
        )
        raise click.ClickException(f"overloaded (load > 100 %): {', '.join(over)}; {fix}")


@hw.command()
@HW_CONFIG_OPTION
@click.option(
    "--duration",
    type=FiniteFloatRange(min=0.0),
    default=0.0,
    help="Stop after this many seconds (0: run until Ctrl-C).",
)
@click.option(
    "--fri-loss",
    type=FiniteFloatRange(0.0, 0.9),
    default=0.0,
    help="Fraction of FRI monitoring messages dropped. Above 0.2 fewer than 80 % of the "
    "cycles are answered: the link's quality is below GOOD and the controller never starts "
    "commanding, as a real one would not.",
)
@click.option(
    "--json", "as_json", is_flag=True, help="Print the final link statistics as JSON only."
)
@run_guarded
def emulate(hardware_path, duration, fri_loss, as_json) -> None:
    """Run every device emulator (virtual CAN buses, FRI, Net F/T, OpenIGTLink on 127.0.0.1)
    with the real drivers connected, and report the link rates once a second.

    A hardware file whose force_sensor.kind is daq (the paper's Mini40 on an NI USB-6009)
    gets an emulated NI DAQ instead of the Net F/T box: the DAQ driver converts its gauge
    voltages with the .cal matrix (force_sensor.daq.calibration, else the shipped synthetic
    Mini40's); NI-DAQmx itself is what is not exercised.

    The CAN buses are python-can ``virtual`` buses, which live inside this process: the
    command exercises the real drivers against the emulators (a soak test / demo).
    """

    from i2snake.config.hardware import load_hardware
    from i2snake.runtime.clock import GcPauses

    hwcfg = load_hardware(hardware_path)
    # a full garbage collection stops the drivers' heartbeat threads for as long as it takes
    # (130–220 ms on a long test session's heap: a lost heartbeat, all axes stopped); the heap
    # built so far is frozen for the run, as in the teleoperation loop
    with GcPauses():
        _emulate(hwcfg, duration, fri_loss, as_json)


DAQ_BLOCK = 4096  #: hw emulate reads at most this many DAQ samples a block
DAQ_POLL = 0.02  #: [s] between its block reads: 160 samples at 8 kHz, well inside the queue


def _emulate(hwcfg, duration: float, fri_loss: float, as_json: bool) -> None:
    from i2snake.drivers.emulated import start_emulated_platform

    from i2snake.errors import I2SnakeError

    try:
        bs, stop = start_emulated_platform(hardware=hwcfg, fri_loss=fri_loss)
    except I2SnakeError as exc:
        if fri_loss > 0.2 and "COMMANDING_ACTIVE" in str(exc):
            raise I2SnakeError(
                f"{exc}: at --fri-loss {fri_loss:g} under 80 % of the cycles are answered, the "
                "quality stays below GOOD and the controller never commands"
            ) from None
        raise
    emus = bs.extra["emulators"]
    daq = hwcfg.force_sensor.kind == "daq"  # the NI DAQ's gauges, read in blocks
    daq_read = [0, 0]  # samples the DAQ driver's block reads returned, and dropped

    def wait(seconds: float) -> None:  # the DAQ's blocks read as the loop reads them
        if not daq:
            time.sleep(seconds)
            return
        end = time.monotonic() + seconds
        while True:
            b = bs.force_sensor.read_block(DAQ_BLOCK)
            daq_read[0] += len(b.t)
            daq_read[1] += b.dropped
            left = end - time.monotonic()
            if left <= 0:
                return
            time.sleep(min(DAQ_POLL, left))

    def ft_count() -> int:  # Net F/T records received, or DAQ samples read
        return daq_read[0] if daq else bs.force_sensor.stats.records

    ft_name = "NI DAQ" if daq else "Net F/T"
    if daq:  # what the DAQ took while the links started is not a rate
        try:
            bs.force_sensor.read_block(DAQ_BLOCK)
        except BaseException:  # (before the loop's own finally: the safe stop here)
            stop()
            raise
    start = time.monotonic()
    last = (
        start,
        emus.arm.cycles,
        {g.name: g.stats.feedback for g in [bs.snake, *bs.instruments]},
        ft_count(),
    )
    # the final rates count from here: what arrived while the links started is not a rate
    base = (
        bs.arm.stats.received,
        last[3],
        {g.name: g.stats.feedback for g in [bs.snake, *bs.instruments]},
    )
    try:
        click.echo(
            f"emulating: CAN {emus.channels}, FRI client {bs.arm.address}, "
            + (
                f"NI DAQ (emulated gauges, {emus.force_sensor.rate:g} Hz), "
                if daq
                else f"Net F/T {emus.force_sensor.address}, "
            )
            + f"OpenIGTLink 127.0.0.1:{emus.master.port} "
            "(Ctrl-C to stop)",
            err=True,
        )
        while duration <= 0 or time.monotonic() - start < duration:
            wait(
                min(1.0, max(0.05, duration - (time.monotonic() - start))) if duration > 0 else 1.0
            )
            now = time.monotonic()
            dt = max(now - last[0], 1e-9)
            fb = {g.name: g.stats.feedback for g in [bs.snake, *bs.instruments]}
            rates = {
                n: (fb[n] - last[2][n]) / dt / len(g.joint_names)
                for n, g in ((g.name, g) for g in [bs.snake, *bs.instruments])
            }
            arm = bs.arm.read()
            ft = ft_count()
            m = bs.master.stats  # (it takes the stream's newest pose when read: no rate here)
            link = "connected" if m.connects and not m.connect_error else m.connect_error or "—"
            click.echo(
                f"t={now - start:6.1f} s  FRI {(emus.arm.cycles - last[1]) / dt:6.0f} Hz "
                f"{arm.session.value} {arm.quality.name}  "
                + "  ".join(f"{n} {r:5.1f} Hz" for n, r in rates.items())
                + f"  {ft_name} {(ft - last[3]) / dt:6.0f} Hz  OpenIGTLink {link}",
                err=True,
            )
            last = (now, emus.arm.cycles, fb, ft)
    except KeyboardInterrupt:
        click.echo("stopping (safe stop of every axis)", err=True)
    finally:
        # copies, taken before the stop: the closing links count their own ends (the
        # OpenIGTLink client's refused reconnect read as a stream error of the run)
        stats = {
            "fri": {**bs.arm.stats.__dict__, "controller_rate_hz": emus.arm.rate()},
            "epos2": {g.name: dict(g.stats.__dict__) for g in [bs.snake, *bs.instruments]},
            **(
                {"daq": {"samples_read": daq_read[0], "dropped": daq_read[1]}}
                if daq
                else {"netft": dict(bs.force_sensor.stats.__dict__)}
            ),
            "igtl": dict(bs.master.stats.__dict__),
            "faults": [g.fault for g in [bs.snake, *bs.instruments] if g.fault],
        }
        try:  # the FRI session at the end: one that dropped is a fault too (it said "none")
            arm_now = bs.arm.read()
            if arm_now.session.value != "COMMANDING_ACTIVE":
                stats["faults"].append(
                    f"FRI session {arm_now.session.value} (quality {arm_now.quality.name}) at "
                    "the end: the controller no longer commands"
                )
        except Exception as exc:  # (a link that failed to read: said, not raised in a finally)
            stats["faults"].append(f"FRI: {exc}")
        elapsed = max(time.monotonic() - start, 1e-9)
        stats["rates_hz"] = {
            "fri_client_received": (bs.arm.stats.received - base[0]) / elapsed,
            ("daq_samples" if daq else "netft_records"): (ft_count() - base[1]) / elapsed,
            **{
                f"epos2_{g.name}_feedback_per_axis": (g.stats.feedback - base[2][g.name])
                / elapsed
                / g.dof
                for g in [bs.snake, *bs.instruments]
            },
        }
        stop()
    if as_json:
        echo_json(stats)
    else:
        click.echo(
            f"FRI: {stats['fri']['received']} received, {stats['fri']['lost']} lost; "
            f"faults: {'; '.join(stats['faults']) or 'none'}"
        )
    sys.stdout.flush()
    if stats["faults"]:
        sys.exit(1)
