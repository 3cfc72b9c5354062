"""Teleoperation on the robot: the real drivers at the addresses of a hardware file
(``i2snake teleop --backend real --hardware FILE``).

:func:`run_on_robot` is the runtime of :func:`~i2snake.runtime.session.run_scenario` with the
simulator replaced by :func:`i2snake.drivers.connect.connect_platform`: the master is the EM
master from PLUS Server, the pedals are the foot switch, the wrench is the handle's F/T
sensor, the arm and the snake are the KUKA (FRI) and the EPOS2 drives — no script, no ground
truth.  The run starts where the robot stands (the runtime commands the measured joints
until a pedal is pressed) and ends after ``duration``, on Ctrl-C or SIGTERM (the platform
holds, then the safe stop), or on a device fault (hold, safe stop; the summary's ``fault``).
From the first device opened to the last closed, SIGINT and SIGTERM lead to the same safe stop
(:class:`SafeStopSignals`): before the loop runs, a :class:`StoppedBySignal` where the program
is, then every open device closed; and once stopping, a further signal is said and ignored, so
that it cuts neither the safe stop nor the recording short.

Before anything can move it tares the F/T sensor: the handle must be left alone for
``tare_seconds`` while the bias is measured with the rest check of ``i2snake calibrate ft``
(a handle that is touched is refused, with nothing moved).  An untared sensor reads its
offset as a push: global positioning would drive the arm with nobody at the handle.  The
payload's weight (the calibration's ``payload`` section, else the platform's
``mount.payload``) at the arm's pose is not part of the bias: the runtime takes it out at
every orientation the handle is turned to.

This path is tested against the emulators on this machine, started on their own at the
addresses a test's hardware file names (``tests/drivers/test_teleop_robot.py``); it has not
been run on a robot.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from i2snake import __version__
from i2snake.config.schema import to_dict
from i2snake.errors import ConfigError, InvalidInput
from i2snake.model.urdf import instrument_prefixes
from i2snake.runtime.clock import WallClock
from i2snake.runtime.emulated_session import JointSpaceMap, _FeedingClock, check_transmission
from i2snake.runtime.teleop import GRAVITY, UNTIL_STOPPED, Summary, TeleopRuntime
from i2snake.teleop.config import TeleopSettings

log = logging.getLogger(__name__)

#: how long the handle is left alone while the F/T bias is measured [s]
TARE_SECONDS = 0.5
#: the ``backend`` a robot recording's metadata names
ROBOT_BACKEND = "real (robot)"


class StoppedBySignal(KeyboardInterrupt):
    """SIGINT or SIGTERM where no loop checks for it (connecting, taring; or a library caller's
    run): raised where the program is, after which the devices open so far are closed."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.name = signal.Signals(signum).name
        super().__init__(f"stopped by {self.name}")


class SafeStopSignals:
    """SIGINT and SIGTERM while the robot's devices are open (see :func:`safe_stop_signals`).

    The first signal: while ``loop`` is set, a stop request in ``requests`` (checked by the run
    loop every tick: it holds and ends); otherwise :class:`StoppedBySignal`, raised at once or,
    during a device's return to its start (:func:`i2snake.backends.returning.returning_safely`),
    once the return is over.  From then on, and
    once ``stopping`` is set (the cleanup has started), every signal is ignored with a line
    saying so: the drives' safe stop, the FRI session's end and the recording's close run to
    their end, then the process exits.
    """

    def __init__(self) -> None:
        self.requests: list[int] = []  #: the signals that asked the loop to stop
        self.loop = False  #: the run loop is running and checks ``requests``
        self.stopping = False  #: a stop has started: further signals are ignored

    def handle(self, signum: int, _frame: object) -> None:
        name = signal.Signals(signum).name
        if self.stopping:
            # straight to the descriptor, not through logging: a handler runs between any two
            # bytecodes of the cleanup, and a buffered stream's write() entered again from a
            # handler raises "reentrant call inside BufferedWriter", which logging's own error
            # report (to the same stderr) re-raises into the cleanup it interrupted
            try:
                os.write(
                    2,
                    f"WARNING {__name__}: {name} ignored: stopping safely (drives, FRI "
                    "session, sensors, then the recording)\n".encode(),
                )
            except OSError:
                pass  # (no stderr: nothing to say it on)
            return
        self.stopping = True
        self.requests.append(signum)
        if not self.loop:
            from i2snake.backends import returning

            if returning.shielded():  # a device's return to its start: raised once it is back
                returning.defer(StoppedBySignal(signum))
                return
            raise StoppedBySignal(signum)


@contextmanager
def safe_stop_signals() -> Iterator[SafeStopSignals]:
    """SIGINT and SIGTERM handled by a :class:`SafeStopSignals` while open (the previous
    handlers are restored).  Outside the main thread, where Python cannot install handlers,
    the signals keep theirs."""
    guard = SafeStopSignals()
    if threading.current_thread() is not threading.main_thread():
        yield guard
        return
    handlers = {sig: signal.signal(sig, guard.handle) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield guard
    finally:
        for sig, handler in handlers.items():
            # (None: a handler not installed from Python, e.g. by an embedding program)
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)


def tare_force_sensor(
    sensor: Any, seconds: float = TARE_SECONDS, weight: np.ndarray | None = None
) -> np.ndarray:
    """Measure the F/T sensor's bias over ``seconds`` with the handle at rest and set it.

    ``weight`` is what the payload weighs on the sensor now (6, sensor frame; from
    :func:`~i2snake.calibration.payload.gravity_wrench` at the arm's pose): it is not bias —
    the runtime takes it out at each orientation — so the bias is the readings less it.
    Returns the bias [N, N·m].  Raises :class:`~i2snake.calibration.errors.NotAtRest` (one
    line) if the samples show a hand on the handle."""
    from i2snake.calibration.ft import estimate_bias

    ts: list[np.ndarray] = []
    ws: list[np.ndarray] = []
    end = time.monotonic() + seconds
    sensor.read_block(1_000_000)  # what came before the tare is not part of it
    while time.monotonic() < end:
        time.sleep(0.01)
        block = sensor.read_block(1_000_000)
        ts.append(block.t)
        ws.append(block.wrench)
    # (a sensor that knows only its newest sample gives it once per read: 50 in 0.5 s)
    fit = estimate_bias(np.concatenate(ts), np.concatenate(ws))
    bias = sensor.bias + fit.bias
    if weight is not None:
        bias = bias - np.asarray(weight, dtype=float).reshape(6)
    sensor.set_bias(bias)
    log.info("F/T tared over %d samples: bias %s", fit.samples, np.round(bias, 4).tolist())
    return bias


def run_on_robot(
    scene: Any,
    hardware: str | Path,
    duration: float | None = None,
    *,
    record: str | Path | None = None,
    overwrite_record: bool = False,
    record_ft_samples: bool = False,
    calibration: str | Path | None = None,
    progress: Callable[[float], None] | None = None,
    pedal_source: object | None = None,
    tare_seconds: float = TARE_SECONDS,
    instruments: bool = False,
    before_connect: Callable[[], None] | None = None,
    target: str = "snake",
) -> Summary:
    """Teleoperate the robot described by ``hardware`` in the three pedal modes.

    Args:
        scene: Scene name or YAML (or a loaded :class:`~i2snake.config.scene.Scene`): the
            platform, the arm base in the world and the RCM at the mouth.
        hardware: The robot's hardware YAML (addresses, drives, F/T, master, pedals).
        duration: Seconds to run; ``None``: until Ctrl-C or SIGTERM.
        record: MCAP file to record to (an existing file is refused unless
            ``overwrite_record``).
        record_ft_samples: Record every F/T sample (``/wrench_samples``), not only the
            newest per master period.
        calibration: A calibration YAML: its ``master`` section registers the tracker to the
            monitor (and sets the motion scale), its ``tendons`` section compensates the snake
            drives, its ``payload`` is taken out of the F/T readings and its ``homing`` sets
            the snake drives' zero (without a ``tendons`` section, whose fit holds the zero
            it was made on); refused if it was made on other devices.
        progress: Called with the run's time every 100 ticks.
        pedal_source: The pedals' event source (default: the evdev device of the file).
        tare_seconds: How long the F/T bias is measured, hands off, before the run [s].
        instruments: Open and drive the instruments' EPOS2 groups too (always when ``target``
            is an instrument).
        target: What the master drives in teleoperation: ``snake`` or an instrument's name
            (``instrument_left``, ``instrument_right``).
        before_connect: Called once the scene, hardware and calibration files have been read
            and checked, right before the first device opens (the command line says there
            what is about to happen: a file refused is never preceded by "connecting").

    Returns:
        The summary; ``summary.fault`` says why a run ended early (a device fault, a stop
        signal), after which every device was stopped.

    Raises:
        StoppedBySignal: SIGINT or SIGTERM before the loop ran, or during it outside the
            ``i2snake`` command line (:data:`i2snake.runtime.clock.CLEAN_STOPS`, where it ends
            the run with its summary instead); every device opened was closed first.
    """
    from i2snake.calibration.compensation import (
        _configured,
        hardware_with_homing,
        load_motor_compensation,
        load_payload,
    )
    from i2snake.calibration.errors import DeviceMismatch
    from i2snake.calibration.files import (
        SECTION_COMMAND,
        SECTION_DEVICE,
        check_devices,
        load_calibration,
        made_in_the_simulator,
    )
    from i2snake.calibration.payload import weigher
    from i2snake.config.hardware import load_hardware
    from i2snake.config.scene import Scene, load_scene
    from i2snake.drivers.connect import check_before_connecting, connect_platform
    from i2snake.runtime.clock import CLEAN_STOPS
    from i2snake.runtime.session import _with_registration

    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise InvalidInput(f"duration must be a positive number of seconds, got {duration!r}")
    sc = scene if isinstance(scene, Scene) else load_scene(scene)
    if target != "snake":  # the master drives an instrument: its drives are opened too
        valid = ["snake", *(name for name, _ in instrument_prefixes(sc.load_platform()))]
        if target not in valid:
            raise InvalidInput(f"target must be one of {', '.join(valid)}, got {target!r}")
        instruments = True
    if sc.transmission.routing != "decoupled":
        raise ConfigError(
            str(sc.source),
            "transmission.routing",
            f"'decoupled' on the robot ({sc.transmission.routing!r} is simulator-only: the "
            "real drives take each section's angle through its own counts_per_rad)",
        )
    platform = sc.load_platform()
    placement = sc.placement
    hw = load_hardware(hardware)
    for w in check_transmission(platform, hw):
        log.warning("%s", w)
    settings = TeleopSettings(record_ft_samples=record_ft_samples)
    # a malformed file: one line, before any device opens
    calib = load_calibration(calibration) if calibration else None
    # (the sections the robot takes: its F/T sensor is tared at each start, whatever made
    # the file's `ft`)
    simulated = [s for s in made_in_the_simulator(calib) if s[0] != "ft"] if calib else []
    if simulated:  # (a sim-made homing was refused as an axis "of no snake", after opening)
        sec, device = simulated[0]
        raise DeviceMismatch(
            f"{calibration}: '{sec}' was made in the simulator ({SECTION_DEVICE[sec]} "
            f"{device!r}), not on this robot; run `i2snake calibrate {SECTION_COMMAND[sec]} "
            "--backend real --hardware FILE` for it"
        )
    if calib is not None and calib.homing is not None and calib.tendons is not None:
        # `calibrate tendons` sweeps the drives as they count, un-homed: its fitted offsets
        # hold the encoders' zero already, and the homing on top would count it twice
        log.warning(
            "%s: its tendon fit carries the drives' zero it was made on; its homing of %s is "
            "not applied on top (both hold while the drives have stayed powered since)",
            calibration,
            calib.homing.date,
        )
    elif calib is not None and calib.homing is not None:
        # the drives' zero as `calibrate home` found it (the software limits the drives are
        # given depend on it: applied before they open; the device check follows the open)
        hw = hardware_with_homing(hw, calib.homing, str(calibration))
        log.warning(
            "%s: snake zero from its homing of %s; it holds while the drives have stayed "
            "powered since (their encoders count from where they power up)",
            calibration,
            calib.homing.date,
        )
    # what the drivers would refuse the file for once some had opened: before any does
    check_before_connecting(hw, pedal_source=pedal_source, source=str(hardware))
    n_instruments = len(instrument_prefixes(platform)) if instruments else 0
    TeleopRuntime.preload(
        platform, placement, settings, JointSpaceMap(), hw.arm.send_period, n_instruments
    )
    # from the first device opened to the last closed: SIGTERM as Ctrl-C, and no second
    # signal cuts the safe stop short
    with safe_stop_signals() as signals:
        if before_connect is not None:
            before_connect()
        devices, stop = connect_platform(
            platform, hw, instruments=instruments, pedal_source=pedal_source
        )
        recorder = None
        try:
            compensation = None
            payload = None
            if calib is not None:
                configured = _configured(devices)
                # each loader checks the section it takes (an `ft` section, which the robot's
                # tare replaces, made on another sensor refused the whole file); the homing
                # was applied before the drives opened, and is checked against them now
                check_devices(calib, configured, str(calibration), ("homing",))
                settings = _with_registration(settings, calibration, configured, take_scale=True)
                if calib.tendons is not None:
                    compensation = load_motor_compensation(calibration, configured, JointSpaceMap())
                payload = load_payload(calibration, configured)
            if payload is None:
                payload = (platform.mount.payload.mass, np.array(platform.mount.payload.com))
            bias = tare_force_sensor(
                devices.force_sensor,
                tare_seconds,
                weight=weigher(platform, placement, *payload, GRAVITY)(devices.arm.read().position),
            )
            if record is not None:
                from i2snake.recording.mcap_log import Recorder

                recorder = Recorder(
                    record,
                    overwrite=overwrite_record,
                    metadata={
                        "version": __version__,
                        "backend": ROBOT_BACKEND,
                        "hardware_file": str(hardware),
                        "hardware": to_dict(hw),
                        "scene": to_dict(sc),
                        "platform": to_dict(platform),
                        "calibration_yaml": (
                            Path(calibration).read_text(encoding="utf-8") if calibration else ""
                        ),
                        "ft_bias": bias,
                        # the weight taken out of every F/T sample: mass [kg], centre of mass [m]
                        "payload": {"mass": float(payload[0]), "com": np.asarray(payload[1])},
                    },
                )
            clock = _FeedingClock(WallClock(tick=hw.arm.send_period), lambda t: None, "wall")
            rt = TeleopRuntime(
                platform,
                placement,
                devices,
                clock,
                settings,
                JointSpaceMap(),
                observer=None,
                recorder=recorder,
                motor_compensation=compensation,
                payload=payload,
                targets={"mouth": np.array(placement.rcm.point, dtype=float)},
            )
            if target != "snake":
                rt.set_target(target)
            clock.restart()  # time 0 = the first tick
            # under the command line a signal now ends the run with its summary (the loop checks)
            signals.loop = CLEAN_STOPS[0]
            return rt.run(
                duration if duration is not None else UNTIL_STOPPED, progress, signals.requests
            )
        finally:
            signals.stopping = True  # nothing may cut the safe stop or the recording short
            signals.loop = False
            stop()  # drives disabled first, then the FRI session, then the sensors
            if recorder is not None:
                recorder.close()
