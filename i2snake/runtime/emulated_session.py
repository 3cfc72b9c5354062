"""A scenario on the real drivers, talking to emulated devices (``--backend real --emulate``).

:func:`run_scenario_emulated` is :func:`~i2snake.runtime.session.run_scenario` with the
simulator replaced by :func:`i2snake.drivers.emulated.start_emulated_platform`: the EPOS2
drives on python-can ``virtual`` buses, the FRI controller with its simulated arm, the Net F/T
box and the PLUS-like OpenIGTLink server on 127.0.0.1, the pedals as an evdev event queue.  The
runtime sees the *real* drivers, on a :class:`~i2snake.runtime.clock.WallClock` at the arm
period (1 ms): the emulators run in real time.

The scenario's scripts enter where a hand would: the master pose and grip are streamed by the
OpenIGTLink emulator (read by the real :class:`~i2snake.drivers.igtl.IgtlMaster`), the pedal
column becomes key presses on the evdev queue (read by
:class:`~i2snake.drivers.pedals.EvdevPedals`), and the handle wrench is loaded on the Net F/T
emulator (read by :class:`~i2snake.drivers.ati.NetFtSensor`).  They are fed once per tick,
before the runtime sleeps to its deadline, on the same wall clock.

Evaluation has no ground truth (``observer=None``): the tip is the forward kinematics of the
*measured* arm and snake joints, and there are no contact forces (the emulators have no anatomy:
a ``contact_force_max`` criterion is vacuous here).

Units: the EPOS2 driver reports and takes *joint* (section) angles — ``counts_per_rad`` of
``hardware.yaml`` holds the capstan ratio (``transmission``) — so the runtime's motor map is
the identity; the ratio itself is the simulator's :func:`~i2snake.sim.transmission.diagonal_map`
(``actuation_radius / capstan_radius``, the roll ``roll_pulley_radius / capstan_radius``), and
a hardware file whose transmissions differ from the platform's gets a warning.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from i2snake import __version__
from i2snake.config.schema import to_dict
from i2snake.errors import ConfigError, InvalidInput
from i2snake.model.urdf import instrument_prefixes
from i2snake.runtime.clock import WallClock
from i2snake.runtime.session import (
    Verdict,
    check_criteria,
    scenario_start,
    scene_for,
    warn_before_the_run,
)
from i2snake.runtime.teleop import Summary, TeleopRuntime
from i2snake.teleop.config import Scenario
from i2snake.teleop.scripted import TrackerNoise, tracker_noise
from i2snake.teleop.scripts import MasterScript, WrenchScript

log = logging.getLogger(__name__)

#: FRI send period of the emulated platform [s].  At 1 ms the ~25 threads of this one Python
#: process (FRI controller and client alone take ~45 % of a core at 1 kHz) starve the runtime:
#: the FRI client answers late, the emulated controller measures quality FAIR and aborts the
#: commanding session (measured; see the drivers README).  At 2 ms the emulator and the
#: driver agree on the period, the runtime ticks every 2 ms and keeps its IK at 1 kHz (two
#: iterations per tick).
EMULATED_ARM_PERIOD = 0.002
#: how long to wait for the first scripted master pose to arrive through OpenIGTLink [s]
MASTER_SETTLE_TIMEOUT = 2.0


@dataclass(frozen=True)
class JointSpaceMap:
    """Section angles ↔ drive positions when the drives already report section angles."""

    def motors_from_sections(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q, dtype=float).copy()

    def sections_from_motors(self, phi: np.ndarray) -> np.ndarray:
        return np.asarray(phi, dtype=float).copy()


def check_transmission(platform: Any, hardware: Any) -> list[str]:
    """Snake axes whose ``transmission`` differs from the platform's capstan ratio (warnings)."""
    t = platform.snake.tendons
    ratio = [t.roll_pulley_radius / t.capstan_radius] + [t.actuation_radius / t.capstan_radius] * 6
    out = []
    for axis, k in zip(hardware.snake.axes, ratio, strict=False):
        if not math.isclose(axis.transmission, k, rel_tol=0.02):
            out.append(
                f"snake axis {axis.name}: transmission {axis.transmission:g} in the hardware "
                f"file, the platform's capstan ratio is {k:g}"
            )
    return out


class _FeedingClock:
    """A wall clock that calls ``feed(t)`` before each wait (the scripted hand's inputs).

    ``script_clock="ticks"``: ``t`` is the next tick's time, ``ticks × tick`` — the time base
    of the simulator's scripts — so a missed deadline delays the hand with the loop instead of
    dropping part of its input.  ``"wall"``: ``t`` is wall time since the start.  The wall
    clock paces the loop and counts its deadline misses either way.
    """

    realtime = True

    def __init__(self, clock: WallClock, feed: Callable[[float], None], script_clock: str) -> None:
        self.clock, self._feed, self.script_clock = clock, feed, script_clock
        self.tick = clock.tick

    @property
    def deadline_misses(self) -> int:
        return self.clock.deadline_misses

    @property
    def ticks(self) -> int:
        return self.clock.ticks

    def now(self) -> float:
        """The loop's time: ``ticks × tick`` (``"ticks"``, as in the simulator, so events,
        modes and recordings line up with a simulated re-run) or wall time (``"wall"``)."""
        if self.script_clock == "ticks":
            return self.clock.ticks * self.tick
        return self.clock.now()

    def restart(self) -> None:
        """Start counting time (and deadlines) from now."""
        self.clock = WallClock(tick=self.tick)

    def wait_next(self) -> None:
        self._feed(self.now() + self.tick if self.script_clock == "ticks" else self.now())
        self.clock.wait_next()


class ScriptFeeder:
    """Plays the scripts into the emulators: master pose → IGTL, pedals → key events,
    wrench → Net F/T.

    Args:
        emulators: :class:`i2snake.drivers.emulated.Emulators`.
        hardware: The hardware configuration (the pedals' key map).
        master: The master script.
        wrench: The handle-wrench script (None: no load).
        inject: Optional ``inject(t, emulators)`` called on every feed (fault injection).
        weight: Optional ``weight()``: what the payload weighs on the sensor now (6, sensor
            frame), added to the wrench on every feed — the platform's ``mount.payload`` at
            the emulated arm's pose, as a real sensor would read it.
        noise: The tracker's noise on the streamed poses (optional).
    """

    def __init__(
        self,
        emulators: Any,
        hardware: Any,
        master: MasterScript,
        wrench: WrenchScript | None,
        inject: Callable[[float, Any], None] | None = None,
        weight: Callable[[], np.ndarray] | None = None,
        noise: TrackerNoise | None = None,
    ) -> None:
        from i2snake.drivers.pedals.keys import key_code

        self.emus, self.master, self.wrench, self.inject = emulators, master, wrench, inject
        self.weight = weight
        self.noise = noise
        self.codes = {p: key_code(k, key=f"keys.{p}") for p, k in hardware.pedals.keys.items()}
        self._held: set[str] = set()

    def pose(self, t: float) -> np.ndarray:
        """The master pose streamed at ``t`` (the script's, with the tracker's noise)."""
        T = self.master.pose(t)
        return T if self.noise is None else self.noise.apply(T, t)

    def __call__(self, t: float) -> None:
        e = self.emus
        e.master.set_pose(self.pose(t), self.master.grip_at(t))
        held = {p.value for p in self.master.pedals_at(t)}
        for p in sorted(self._held - held):
            e.pedals.release(self.codes[p])
        for p in sorted(held - self._held):
            e.pedals.press(self.codes[p])
        self._held = held
        if self.wrench is not None or self.weight is not None:
            w = np.zeros(6) if self.wrench is None else np.asarray(self.wrench.at(t), float)
            if self.weight is not None:
                w = w + self.weight()
            e.force_sensor.set_wrench(w[:3], w[3:])
        if self.inject is not None:
            self.inject(t, e)


def _wait_for_master(devices: Any, T_expected: np.ndarray, timeout: float) -> None:
    """Wait until the master driver reads the pose the feeder has just set."""
    import time

    from i2snake.backends.base import BackendError
    from i2snake.errors import I2SnakeError

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if np.allclose(devices.master.read().T_tracker_master, T_expected, atol=1e-6):
                return
        except BackendError:
            pass
        time.sleep(0.005)
    raise I2SnakeError(
        f"the emulated OpenIGTLink master did not deliver the script's first pose within "
        f"{timeout:g} s"
    )


def run_scenario_emulated(
    scenario: Scenario,
    *,
    record: str | Path | None = None,
    overwrite_record: bool = False,
    progress: Callable[[float], None] | None = None,
    duration: float | None = None,
    hardware: Any = None,
    inject: Callable[[float, Any], None] | None = None,
    timing_margin: float = 4.0,
    arm_period: float | None = EMULATED_ARM_PERIOD,
    script_clock: str = "ticks",
    instruments: bool = False,
) -> tuple[Summary, Verdict]:
    """Run a scenario on the real drivers against emulated devices, in real time.

    Args:
        scenario: The scenario (its scene gives the placement and the platform).
        record: Optional MCAP file (a file already there is refused).
        overwrite_record: Replace a file already at ``record``.
        progress: Called with the clock time every 100 ticks.
        duration: Seconds to run (default: the scenario's).
        hardware: The hardware configuration (default: ``assets/config/hardware.yaml``);
            only the device parameters are used, every address is replaced by the emulators'.
        inject: ``inject(t, emulators)`` called every tick, for fault injection in tests
            (e.g. ``emulators.can["snake"].stop_heartbeat(3)``).
        timing_margin: See :func:`~i2snake.drivers.emulated.start_emulated_platform`.
        arm_period: FRI send period [s] for this run, which is also the runtime's tick
            (default :data:`EMULATED_ARM_PERIOD`; None: ``arm.send_period`` of the hardware
            file, 1 ms).  The FRI emulator and
            driver both use it; the IK keeps its rate (``rates.ik``: iterations per tick).
        script_clock: ``"ticks"`` (default): the scripts are played on the loop's tick time,
            as in the simulator; ``"wall"``: on wall time (a late loop then loses input).
        instruments: Emulate and drive the two instruments' EPOS2 groups too (always when
            the scenario's ``target`` is an instrument).  A scenario whose master drives the
            snake does not use them, so by default they (and a bus used only by them) are
            left out: a fifth of a core less for this one Python process, which more than
            halves the deadline misses (measured on ``lookback_free``: 600–700 against
            1500–1600 of 4500 ticks).

    Returns:
        ``(summary, verdict)`` as :func:`~i2snake.runtime.session.run_scenario`; when a device
        fault ended the run early, ``summary.fault`` says why (and the devices were stopped).
    """
    from i2snake.config.hardware import load_hardware
    from i2snake.drivers.emulated import start_emulated_platform

    if scenario.calibration:  # its criteria were written for the calibrated run: not run
        raise ConfigError(  # as if it had none
            scenario.source or "scenario",
            "scenario.calibration",
            f"{scenario.calibration!r}: a calibration is not wired into --backend real "
            "--emulate yet (the emulated drives have no backlash to compensate); run it in "
            "the simulator",
        )
    master = MasterScript.load(scenario.path_of(scenario.master))
    wrench = WrenchScript.load(scenario.path_of(scenario.wrench)) if scenario.wrench else None
    scene = scene_for(scenario)
    if scene.transmission.routing != "decoupled":
        raise ConfigError(
            str(scene.source),
            "transmission.routing",
            f"'decoupled' with --backend real ({scene.transmission.routing!r} is "
            "simulator-only: the real drives take each section's angle through its own "
            "counts_per_rad in hardware.yaml)",
        )
    platform = scene.load_platform()
    placement = scene.placement
    if script_clock not in ("ticks", "wall"):
        raise InvalidInput(f"script_clock must be 'ticks' or 'wall', got {script_clock!r}")
    hw = hardware or load_hardware()
    if scenario.target != "snake":  # the master drives an instrument: its drives are needed
        instruments = True
    if not instruments:
        hw = hw.snake_only()
    if arm_period is not None:
        if not 0.001 <= arm_period <= 0.1:
            raise InvalidInput(f"arm_period must be 1..100 ms (FRI), got {arm_period * 1e3:g} ms")
        hw = dataclasses.replace(hw, arm=dataclasses.replace(hw.arm, send_period=arm_period))
    for w in check_transmission(platform, hw):
        log.warning("%s", w)
    q_arm, q_snake = scenario_start(scenario, platform, placement)
    warn_before_the_run(scenario, master, wrench, duration)  # (after the errors)
    if scenario.phantom:
        log.info(
            "%s: the emulated devices have no anatomy; contact forces are not measured",
            scenario.name,
        )
    recorder = None
    stop: Callable[[], None] | None = None
    # the compiled kernels are loaded before the drivers and emulators start (see preload)
    TeleopRuntime.preload(
        platform,
        placement,
        scenario.teleop,
        JointSpaceMap(),
        hw.arm.send_period,
        instruments=len(instrument_prefixes(platform)) if instruments else 0,
    )
    try:
        devices, stop = start_emulated_platform(
            platform,
            hw,
            arm_q0=q_arm,
            snake_q0=q_snake,
            seed=scenario.seed,
            timing_margin=timing_margin,
        )
        emus = devices.extra["emulators"]
        weight = None
        if platform.mount.payload.mass > 0:  # the sensor reads what hangs on it
            from i2snake.calibration.payload import weigher
            from i2snake.runtime.teleop import GRAVITY

            pl = platform.mount.payload
            weigh = weigher(platform, placement, pl.mass, pl.com, GRAVITY)
            weight = lambda: weigh(emus.arm.q.copy())  # noqa: E731
        feeder = ScriptFeeder(
            emus,
            devices.extra["hardware"],
            master,
            wrench,
            inject,
            weight,
            noise=tracker_noise(scenario),
        )
        feeder(0.0)
        _wait_for_master(devices, feeder.pose(0.0), MASTER_SETTLE_TIMEOUT)
        if record is not None:
            from i2snake.recording.mcap_log import Recorder

            recorder = Recorder(
                record,
                overwrite=overwrite_record,
                metadata={
                    "version": __version__,
                    "backend": "real (emulated devices)",
                    "scenario": to_dict(scenario),
                    # absolute: a replay from another folder finds the scripts it names
                    "scenario_file": str(Path(scenario.source).absolute())
                    if scenario.source
                    else "",
                    "master_csv": master.text,
                    "wrench_csv": wrench.text if wrench is not None else "",
                    "platform": to_dict(platform),
                    "scene": to_dict(scene),
                },
            )
        clock = _FeedingClock(WallClock(tick=hw.arm.send_period), feeder, script_clock)
        rt = TeleopRuntime(
            platform,
            placement,
            devices,
            clock,
            scenario.teleop,
            JointSpaceMap(),
            observer=None,
            recorder=recorder,
            targets={"mouth": np.array(placement.rcm.point, dtype=float)},
        )
        if scenario.target != "snake":  # (it drove the snake, and measured the snake's tip)
            rt.set_target(scenario.target)
        clock.restart()  # time 0 = the first tick (building the runtime took a while)
        from i2snake.sim.gui import stop_requests

        with stop_requests(
            headless=True
        ) as stop_signals:  # Ctrl-C / SIGTERM: hold, then the safe stop
            summary = rt.run(
                duration if duration is not None else scenario.duration, progress, stop_signals
            )
    finally:
        if stop is not None:
            stop()  # drivers first (motors disabled, FRI session ended), then the emulators
        if recorder is not None:
            recorder.close()
    return summary, check_criteria(summary, scenario.criteria)
