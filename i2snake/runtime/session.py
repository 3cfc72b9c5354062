"""Assemble a run: a scene's world (sim) or the drivers (real), the scripts, the runtime.

``run_scenario`` is what ``i2snake simulate`` and the headless ``i2snake teleop`` call.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from i2snake import __version__
from i2snake.backends.base import BackendSet, Pedal, Pedals, PedalState
from i2snake.config.schema import to_dict
from i2snake.errors import ConfigError, I2SnakeError
from i2snake.model.chain import homogeneous, rpy_matrix
from i2snake.runtime.clock import SimClock
from i2snake.runtime.teleop import Summary, TeleopRuntime
from i2snake.teleop.config import Criteria, Scenario, TeleopSettings
from i2snake.teleop.scripted import ScriptedMaster, ScriptedPedals, tracker_noise
from i2snake.teleop.scripts import MasterScript, WrenchScript, held_past_the_end

log = logging.getLogger(__name__)


class WorldObserver:
    """Ground truth of a simulated world, for evaluation only."""

    def __init__(self, world: Any) -> None:
        self.world = world

    def tip_pose(self) -> np.ndarray:
        return self.world.link_frame("snake_tip").T

    def snake_base_pose(self) -> np.ndarray:
        return self.world.link_frame("snake_base").T

    def link_pose(self, link: str) -> np.ndarray:
        return self.world.link_frame(link).T

    def contact_force(self) -> tuple[float, list[Any]]:
        contacts = self.world.contacts()
        return (max((c.force for c in contacts), default=0.0), contacts)

    def joint_positions(self) -> dict[str, Any]:
        """Every joint of the simulated platform [rad], as the physics has them: the iiwa (7),
        the snake's 25 (roll + 24 half joints, URDF order: backlash, stretch and contact
        included) and each instrument's (5 + grasper).  Recorded as ``/ground_truth`` so that
        the run can be drawn as it was (``i2snake plot``'s time-lapse pictures)."""
        w = self.world
        return {
            "arm_rad": w.arm_state()[0],
            "snake_joints_rad": w.ground_truth_half_joint_angles(),
            "instruments_rad": {n: w.instrument_state(n)[0] for n in w.instrument_names},
        }


#: how a measure must stand to its limit, and the sign that says so
BOUND_SIGNS = {"max": "≤", "min": "≥", "equal": "="}


@dataclass
class Verdict:
    """Pass/fail of each criterion: ``(name, passed, measured, limit)``, and in ``bounds``
    (one per check) whether the limit is a maximum, a minimum or the value wanted
    (:data:`BOUND_SIGNS`)."""

    checks: list[tuple[str, bool, float, float]] = field(default_factory=list)
    bounds: list[str] = field(default_factory=list)
    #: per check, the criterion's own name (``name`` without what follows it in parentheses,
    #: e.g. "(not measured: …)"): what a CI's history keys on, the same in every run
    criteria: list[str] = field(default_factory=list)

    def add(self, name: str, passed: bool, measured: float, limit: float, bound: str) -> None:
        if bound not in BOUND_SIGNS:
            raise ValueError(f"bound: expected one of {sorted(BOUND_SIGNS)}, got {bound!r}")
        self.checks.append((name, passed, measured, limit))
        self.bounds.append(bound)
        self.criteria.append(name.split(" (", 1)[0])

    @property
    def passed(self) -> bool:
        return all(ok for _, ok, _, _ in self.checks)

    def rows(self) -> list[dict]:
        """The checks as the JSON documents print them."""
        return [
            {"name": n, "criterion": c, "passed": ok, "measured": m, "limit": lim, "bound": b}
            for (n, ok, m, lim), b, c in zip(self.checks, self.bounds, self.criteria, strict=True)
        ]


def warn_before_the_run(
    scenario: Scenario,
    master: MasterScript,
    wrench: WrenchScript | None,
    duration: float | None = None,
) -> None:
    """Log a warning for what a scenario holds past its scripts' end
    (:func:`~i2snake.teleop.scripts.held_past_the_end`), and for a scenario with no criterion
    to check (it passes whatever happens)."""
    for line in held_past_the_end(
        master, wrench, scenario.duration if duration is None else duration
    ):
        log.warning("%s", line)
    if not check_criteria(Summary(), scenario.criteria).checks:
        log.warning(
            "%s: no criterion to check (no_limit_violations is false and no other is given): "
            "the run passes whatever happens",
            scenario.source or scenario.name,
        )


def check_criteria(summary: Summary, c: Criteria) -> Verdict:
    """Compare a run's summary with a scenario's criteria."""
    v = Verdict()
    # measured only while their modes run (and the tip only while teleoperation tracks the
    # master: refused — the shaft far from the mouth — or the master stale for the whole
    # press, 1.4 s of it read a tip error of 0.0 and passed a 0.1 mm criterion)
    unmeasured = summary.not_measured()

    def at_most(name: str, measured: float, limit: float | None) -> None:
        if limit is None:
            return
        if name in unmeasured:  # a run that did not measure it has not met the criterion
            v.add(f"{name} (not measured: {unmeasured[name]})", False, math.nan, limit, "max")
            return
        if math.isnan(measured):  # (a contact force without an observer: no contact sensing)
            v.add(f"{name} (not measured)", False, math.nan, limit, "max")
            return
        v.add(name, measured <= limit, measured, limit, "max")

    def at_least(name: str, measured: float, limit: float | None) -> None:
        if limit is not None:
            v.add(name, measured >= limit, measured, limit, "min")

    at_most("tip_tracking_error_max_m", summary.tip_tracking_error_max_m, c.tip_tracking_error_max)
    at_most("rcm_error_max_m", summary.rcm_error_max_m, c.rcm_error_max)
    at_most("contact_force_max_n", summary.contact_force_max_n, c.contact_force_max)
    at_most("ee_drift_nullspace_max_m", summary.ee_drift_nullspace_max_m, c.ee_drift_nullspace_max)
    at_least("elbow_travel_m", summary.elbow_travel_m, c.elbow_travel_min)
    at_least("tip_bend_max_rad", summary.tip_bend_max_rad, c.tip_bend_min)
    at_least("arm_travel_m", summary.arm_travel_m, c.arm_travel_min)
    if c.no_limit_violations:
        v.add(
            "limit_violations",
            summary.limit_violations == 0,
            float(summary.limit_violations),
            0.0,
            "equal",
        )
    if c.reach_target is not None:
        d = summary.target_distance_min_m.get(c.reach_target.name, math.inf)
        v.add(
            f"reach {c.reach_target.name}",
            d <= c.reach_target.tolerance,
            d,
            c.reach_target.tolerance,
            "max",
        )
    if summary.fault:  # a device fault or a stop: whatever was measured, the run did not pass
        v.add("ran to the end without a fault", False, 1.0, 0.0, "equal")
    return v


class OutOfReach(I2SnakeError):
    """:func:`start_configuration`: the arm cannot put the snake base there."""


def start_configuration(
    runtime_platform: Any, placement: Any, insertion: float, q_snake: np.ndarray
) -> np.ndarray:
    """iiwa joints that put the snake base ``insertion`` metres along the RCM normal, aligned
    with the RCM frame, solved from ``placement.arm_home``."""
    from i2snake.control import ArmIK
    from i2snake.model.iiwa import ArmModel

    arm = ArmModel(runtime_platform)
    T_wb = homogeneous(rpy_matrix(placement.arm_base.rpy), np.array(placement.arm_base.xyz))
    T_target = np.linalg.inv(T_wb) @ placement.rcm.frame() @ homogeneous(p=(0.0, 0.0, insertion))
    res = ArmIK(arm, "snake_base").solve(
        np.array(placement.arm_home), T_target, tol=1e-10, max_iterations=200
    )
    if not res.converged:
        raise OutOfReach(
            f"the iiwa cannot put the snake base {insertion:+.3f} m along the insertion axis "
            f"(IK residual {res.position_error_m * 1e3:.2f} mm)"
        )
    return res.q


def scene_for(scenario: Scenario) -> Any:
    """The scenario's scene, with its ``ideal_transmission`` and ``phantom`` overrides."""
    import dataclasses

    from i2snake.config.scene import list_scenes, load_scene

    path = Path(scenario.scene)  # a file the user named (a bare name: the loader's message)
    if path.suffix in (".yaml", ".yml") and not path.exists():
        raise ConfigError(
            scenario.source or "scenario",
            "scenario.scene",
            f"{path}: file not found (a shipped scene is named without .yaml: "
            f"{', '.join(list_scenes())})",
        )
    scene = load_scene(scenario.scene)
    if scenario.ideal_transmission:
        tr = scene.transmission
        zero = (0.0,) * 7
        scene = dataclasses.replace(
            scene,
            transmission=dataclasses.replace(
                tr,
                ground_truth_backlash=zero,
                ground_truth_elongation=zero,
                ground_truth_compliance=zero,
            ),
        )
    if not scenario.phantom:
        scene = dataclasses.replace(
            scene, phantom=dataclasses.replace(scene.phantom, enabled=False)
        )
    return scene


def scenario_start(
    scenario: Scenario, runtime_platform: Any, placement: Any
) -> tuple[np.ndarray, np.ndarray]:
    """``(q_arm, q_snake)`` of the scenario's ``start``: its snake shape, refused beyond the
    snake's limits (it had run, the devices clamping it), and the iiwa joints that put the
    snake base at its insertion (:func:`start_configuration`)."""
    from i2snake.errors import NotWithinLimits
    from i2snake.model.snake import SnakeModel

    q_snake = np.array(scenario.start.snake, dtype=float)
    try:
        SnakeModel(runtime_platform.snake).check_q(q_snake, limits=True)
    except NotWithinLimits as exc:
        raise ConfigError(scenario.source or "scenario", "scenario.start.snake", str(exc)) from None
    try:
        q_arm = start_configuration(runtime_platform, placement, scenario.start.insertion, q_snake)
    except OutOfReach as exc:  # (millimetres typed for metres, most likely)
        raise ConfigError(
            scenario.source or "scenario", "scenario.start.insertion", f"{exc}: out of reach"
        ) from None
    return q_arm, q_snake


def run_scenario(
    scenario: Scenario,
    *,
    record: str | Path | None = None,
    overwrite_record: bool = False,
    gui: bool = False,
    progress: Callable[[float], None] | None = None,
    master_dropout: tuple[float, float] | None = None,
    duration: float | None = None,
    master: MasterScript | None = None,
    wrench: WrenchScript | None = None,
    calibration: str | Path | None = None,
    scene: Any = None,
    platform: Any = None,
    tick_clock: Callable[[], float] | None = None,
    tick_log: list[tuple[float, str]] | None = None,
) -> tuple[Summary, Verdict]:
    """Run a scenario headless in the simulator; return the summary and the verdict.

    ``tick_clock`` and ``tick_log`` (``i2snake bench loop``): each tick's own cost — the
    control loop, without the physics step and without the simulator's observer (contacts,
    true poses: the robot has none) — is appended to ``tick_log`` as ``(seconds on
    tick_clock, mode)``.

    ``record``: an MCAP file to record to; a file already there is refused (a
    :class:`~i2snake.recording.mcap_log.RecordingError`) unless ``overwrite_record``.
    ``master``/``wrench`` override the scenario's script files (replay of a recording).
    ``calibration`` overrides the scenario's ``calibration`` file (``""``: run without one);
    its tendon section becomes the runtime's ``motor_compensation`` (refused, with a one-line
    error, if it was made on other devices).  ``scene`` (a :class:`~i2snake.config.scene.Scene`,
    the scenario's overrides already applied) and ``platform`` override the scene the
    scenario names and its platform (a recording's copies).
    """
    from i2snake.calibration.compensation import (
        _configured,
        load_motor_compensation,
        load_payload,
    )
    from i2snake.calibration.files import load_for_devices
    from i2snake.sim import World
    from i2snake.sim.gui import stop_requests

    if master is None:
        master = MasterScript.load(scenario.path_of(scenario.master))
    if wrench is None and scenario.wrench:
        wrench = WrenchScript.load(scenario.path_of(scenario.wrench))
    world = World(
        scene if scene is not None else scene_for(scenario),
        gui=gui,
        seed=scenario.seed,
        platform=platform,
    )
    recorder = None
    try:
        placement = world.scene.placement
        q_arm, q_snake = scenario_start(scenario, world.platform, placement)
        warn_before_the_run(scenario, master, wrench, duration)  # (after the errors)
        world.reset_state(q_arm, q_snake)
        deepest, points = world.penetration()
        if points:  # it would be thrown about on the first step: every number after is void
            raise ConfigError(
                scenario.source or "scenario",
                "scenario.start",
                f"at its start (insertion {scenario.start.insertion:g} m) the robot cuts "
                f"{deepest * 1e3:.1f} mm into the phantom or an obstacle ({points} contact "
                "points): start it outside (start.insertion, start.snake)",
            )
        sim = world.backends()
        now = lambda: world.t  # noqa: E731
        devices = BackendSet(
            snake=sim.snake,
            arm=sim.arm,
            force_sensor=sim.force_sensor,
            master=ScriptedMaster(
                master,
                now,
                scenario.teleop.rates.master,
                max_age=scenario.teleop.safety.master_max_age,
                dropout=master_dropout,
                noise=tracker_noise(scenario),
            ),
            pedals=ScriptedPedals(master, now),
            instruments=sim.instruments,
            camera=sim.camera,
        )
        if wrench is not None:  # sampled by the sensor at each of its sample times (8 kHz)
            sim.force_sensor.set_source(wrench)
        if calibration is None:
            calibration = scenario.path_of(scenario.calibration) if scenario.calibration else ""
        # a script is not a device: it stands in for the master the calibration was made on
        configured = {k: v for k, v in _configured(devices).items() if k != "master"}
        compensation = None
        # made on other devices: refused first (one line naming the section and the device)
        cal = load_for_devices(calibration, configured) if calibration else None
        if cal is not None and cal.tendons is None and cal.master is None and cal.payload is None:
            # a file with none of the sections a run takes is a mistake, said as one
            from i2snake.calibration.errors import CalibrationError

            raise CalibrationError(
                f"{calibration}: none of its sections is one a simulated run takes (tendons, "
                f"master, payload); it has {', '.join(cal.sections()) or 'none'} (on the "
                "robot, homing is the snake drives' zero; the F/T bias is tared at each start)"
            )
        if cal is not None and cal.tendons is not None:
            compensation = load_motor_compensation(calibration, configured, world.capstan_map)
        settings = _with_registration(scenario.teleop, calibration, configured)
        targets = dict(getattr(world, "target_positions", {}))
        targets["mouth"] = np.array(placement.rcm.point, dtype=float)
        reach = scenario.criteria.reach_target
        if reach is not None and reach.name not in targets:  # now, not as a failure at the end
            raise ConfigError(
                scenario.source,
                "scenario.criteria.reach_target.name",
                f"unknown target {reach.name!r}; the scene has: {', '.join(sorted(targets))}",
            )
        timed = tick_clock is not None and tick_log is not None
        step, observer = world.step, (None if timed else WorldObserver(world))
        since = [0.0]  # when the last physics step ended, on tick_clock
        if timed:

            def step() -> None:  # the time since the last step ended is the tick's own
                t0 = tick_clock()
                tick_log.append((t0 - since[0], rt.modes.mode.value))
                world.step()
                since[0] = tick_clock()

        rt = TeleopRuntime(
            world.platform,
            placement,
            devices,
            SimClock(world.dt, step),
            settings,
            world.capstan_map,
            observer=observer,
            targets=targets,
            motor_compensation=compensation,
            payload=load_payload(calibration, configured),
            gravity=world.scene.physics.gravity,
        )
        # opened only now that every input has been checked: a run that cannot start leaves
        # an existing recording at that path as it was
        if record is not None:
            from i2snake.recording.mcap_log import Recorder

            recorder = rt.recorder = Recorder(
                record,
                overwrite=overwrite_record,
                metadata={
                    "version": __version__,
                    "scenario": to_dict(scenario),
                    # absolute: a replay from another folder finds the scripts it names
                    "scenario_file": str(Path(scenario.source).absolute())
                    if scenario.source
                    else "",
                    "master_csv": master.text,
                    "wrench_csv": wrench.text if wrench is not None else "",
                    "platform": to_dict(world.platform),
                    "scene": to_dict(world.scene),
                    "calibration_yaml": Path(calibration).read_text(encoding="utf-8")
                    if calibration
                    else "",
                },
            )
        if scenario.target != "snake":
            rt.set_target(scenario.target)
        if timed:
            since[0] = tick_clock()  # building the runtime is not a tick
        with stop_requests(headless=True) as stop:
            summary = rt.run(
                duration if duration is not None else scenario.duration, progress, stop
            )
    finally:
        if recorder is not None:
            recorder.close()
        world.close()
    return summary, check_criteria(summary, scenario.criteria)


def _with_registration(
    settings: Any, calibration: str | Path | None, devices: Any, *, take_scale: bool = False
) -> Any:
    """``settings`` with ``R_monitor_tracker`` from the calibration's master registration
    (``i2snake calibrate master``), if it has one; refused if made on other devices.

    ``take_scale``: also the motion scale stored with it (``calibrate master --scale``) — for
    a live master, whose settings are the defaults; a scripted scenario keeps its own scale,
    part of what its criteria were written for."""
    import dataclasses

    from i2snake.calibration.compensation import load_master_registration

    found = load_master_registration(calibration, devices)
    if found is None:
        return settings
    R, scale = found
    log.info("master registration from %s", calibration)
    changes: dict[str, Any] = {"R_monitor_tracker": tuple(tuple(map(float, r)) for r in R)}
    if take_scale:
        log.info("motion scale %.3g from %s", scale, calibration)
        changes["scale"] = scale
    return dataclasses.replace(settings, **changes)


class HeldPedals(Pedals):
    """One pedal held for the whole run (a live master without a pedal device)."""

    def __init__(self, pedal: str, now: Callable[[], float]) -> None:
        super().__init__(f"held {pedal} pedal")
        self._held = frozenset() if pedal == "none" else frozenset({Pedal(pedal)})
        self._now = now

    def now(self) -> float:
        return self._now()

    def _read(self) -> PedalState:
        return PedalState(self._now(), self._held)


def run_live_master(
    scene: Any,
    master: Any,
    duration: float,
    *,
    pedal: str = "teleop",
    start_insertion: float = -0.33,
    record: str | Path | None = None,
    overwrite_record: bool = False,
    record_ft_samples: bool = False,
    calibration: str | Path | None = None,
    progress: Callable[[float], None] | None = None,
    target: str = "snake",
) -> Summary:
    """Teleoperate the simulated platform from a live master backend (e.g. OpenIGTLink), the
    simulation paced to the wall clock, with one pedal held; ``target``: what the master
    drives (``snake`` or an instrument's name).

    ``calibration``: a calibration YAML whose ``master`` section (``i2snake calibrate
    master``) gives the tracker-to-monitor rotation of the mapping (identity without one); a
    file made on another master is refused before anything starts (one made on the
    simulator's master, which registers a hidden tracker, has its registration left out).
    """
    from i2snake.calibration.procedures import device_ids

    try:
        settings = _with_registration(
            TeleopSettings(record_ft_samples=record_ft_samples),
            calibration,
            device_ids(master=master),
            take_scale=True,
        )
    except BaseException:
        master.close()
        raise
    from i2snake.runtime.clock import PacedSimClock
    from i2snake.sim import World
    from i2snake.sim.gui import stop_requests

    world = World(scene)
    recorder = None
    try:
        placement = world.scene.placement
        q_arm = start_configuration(world.platform, placement, start_insertion, np.zeros(7))
        world.reset_state(q_arm, np.zeros(7))
        sim = world.backends()
        devices = BackendSet(
            snake=sim.snake,
            arm=sim.arm,
            force_sensor=sim.force_sensor,
            master=master,
            pedals=HeldPedals(pedal, lambda: world.t),
            instruments=sim.instruments,
            camera=sim.camera,
        )
        if record is not None:
            from i2snake.recording.mcap_log import Recorder

            recorder = Recorder(
                record,
                overwrite=overwrite_record,
                metadata={
                    "version": __version__,
                    "scene": scene if isinstance(scene, str) else to_dict(scene),
                    "live_master": master.name,
                },
            )
        rt = TeleopRuntime(
            world.platform,
            placement,
            devices,
            PacedSimClock(world.dt, world.step),
            settings,
            world.capstan_map,
            observer=WorldObserver(world),
            recorder=recorder,
            gravity=world.scene.physics.gravity,
        )
        if target != "snake":
            rt.set_target(target)
        with stop_requests(headless=True) as stop:
            return rt.run(duration, progress, stop)
    finally:
        if recorder is not None:
            recorder.close()
        master.close()
        world.close()
