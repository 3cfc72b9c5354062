"""The multi-rate teleoperation runtime: pedals, master and handle → modes → IK → motors.

One tick is one arm period (1 ms).  Every tick, in this order::

    read pedals → mode machine (a change holds and clutches)
    read the F/T sensor's block (every sample since the last tick: 8 at 8 kHz)
      → admittance, 20 steps of 50 µs ending at the newest sample, each taking the newest
        sample at or before it                                                   [global]
      → Eq. 16 with the tick's held-sample mean force                           [nullspace]
    every master period (10 ms): read the master → clutched, scaled camera-frame target
    IK: one dual-step iteration [teleop] / iiwa DLS [global] / Eq. 16 null space [nullspace]
    safety: limits, speed, RCM, stale master → hold, with an event
    send the arm command (every tick); every snake period (10 ms): the snake motors
    clock.wait_next()   (simulated: one physics step; real: sleep to the deadline)

The runtime sees only the backend roles (:mod:`i2snake.backends.base`), so the same code runs
the simulator and the real robot.  Evaluation (tip error against the command, contact forces)
reads an optional :class:`Observer` — the simulator's ground truth, or nothing on hardware,
where the tip is then taken from the forward kinematics of the measured joints.  The control
path never reads the observer.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import pinocchio as pin

from i2snake.backends._checks import warm_up as warm_up_checks
from i2snake.backends.base import BackendError, BackendSet, StaleData, WrenchBlock
from i2snake.config.placement import Placement
from i2snake.config.platform import Platform
from i2snake.control import (
    Admittance,
    ArmIK,
    CollisionPrevention,
    DualStepIK,
    DualStepParams,
    InstrumentIK,
    grasper_command,
)
from i2snake.control.dls import DlsParams
from i2snake.control.nullspace import elbow_force_map
from i2snake.control.rcm import rcm_distance
from i2snake.errors import ConfigError, I2SnakeError, InvalidInput
from i2snake.model.chain import homogeneous, rpy_matrix
from i2snake.model.instrument import InstrumentModel
from i2snake.model.urdf import instrument_prefixes
from i2snake.runtime._kernels import (
    append_clipped,
    clip_rate_range,
    distance3,
    first_beyond_range,
    handle_wrenches,
    held_mean,
    limit_step,
    se3_translation_limit,
    world_distance,
)
from i2snake.runtime.clock import GcPauses
from i2snake.teleop.config import TeleopSettings
from i2snake.teleop.mapping import ClutchedMapping
from i2snake.teleop.modes import Mode, ModeMachine

log = logging.getLogger(__name__)
#: a run without a duration: until Ctrl-C / SIGTERM (a week, in ticks; the robot's default)
UNTIL_STOPPED = 7 * 24 * 3600.0


class MotorMap(Protocol):
    """Snake section angles ↔ capstan angles (the tendon model, or a calibrated one)."""

    def motors_from_sections(self, q: np.ndarray) -> np.ndarray: ...

    def sections_from_motors(self, phi: np.ndarray) -> np.ndarray: ...


class Observer(Protocol):
    """Evaluation-only view of the true world (the simulator's ground truth)."""

    def tip_pose(self) -> np.ndarray: ...

    def snake_base_pose(self) -> np.ndarray: ...

    def contact_force(self) -> tuple[float, list[Any]]: ...


class Clock(Protocol):
    """The runtime's clock (:mod:`i2snake.runtime.clock`)."""

    tick: float
    deadline_misses: int

    def now(self) -> float: ...

    def wait_next(self) -> None: ...


@dataclass
class Event:
    """Something worth a line in the log and the recording."""

    t: float
    kind: str
    text: str


@dataclass
class Summary:
    """What ``i2snake teleop --json`` prints at the end of a run (SI units)."""

    tip_tracking_error_max_m: float = 0.0
    tip_tracking_error_mean_m: float = 0.0
    rcm_error_max_m: float = 0.0
    contact_force_max_n: float = 0.0  #: NaN: not measured (no observer: nothing senses contact)
    limit_violations: int = 0
    deadline_misses: int = 0
    mode_seconds: dict[str, float] = field(default_factory=dict)
    ee_drift_nullspace_max_m: float = 0.0
    # extras (not in the contract, useful to scenarios)
    duration_s: float = 0.0
    wall_seconds: float = 0.0
    elbow_travel_m: float = 0.0
    arm_travel_m: float = 0.0
    tip_bend_max_rad: float = 0.0
    target_distance_min_m: dict[str, float] = field(default_factory=dict)
    holds: int = 0
    events: list[dict] = field(default_factory=list)
    master_to_command_latency_max_s: float = 0.0
    #: the tip from the forward kinematics of the measured joints against the command: what
    #: the control loop itself achieves (on hardware, without an observer, this is the
    #: tip tracking error); the true tip adds the joints' own lag behind the motors
    tip_tracking_error_fk_max_m: float = 0.0
    #: how many times the tip tracking error was measured (at 100 Hz, while teleoperation
    #: tracks the master: not while it is refused, clutched or the master stale); none, and
    #: the tip criterion was not measured, however long teleoperation's pedal was held
    tip_tracking_samples: int = 0
    #: of those, how many had the snake's tip as the target (the only one whose measured
    #: joints' forward kinematics is ``tip_tracking_error_fk_max_m``)
    tip_tracking_fk_samples: int = 0
    fault: str = ""  #: why a device fault ended the run early ("" if it ran to the end)
    #: the garbage collector inside the loop (the heap built before it is frozen): how many
    #: collections ran and the longest stop of every thread [s]
    gc_collections: int = 0
    gc_pause_max_s: float = 0.0
    #: the F/T stream: samples the loop took (8 per 1 ms tick at 8 kHz), samples dropped
    #: before it could (the oldest beyond a block's bound or the driver's queue) and samples
    #: the transport lost (sequence gaps)
    ft_samples: int = 0
    ft_samples_dropped: int = 0
    ft_samples_lost: int = 0

    def not_measured(self) -> dict[str, str]:
        """``{measure: why}`` for each measure this run did not take: the modes it is taken
        in never ran, or teleoperation ran and never tracked the master.  (A NaN measure —
        nothing senses contact, a reading that was not a number — says so itself.)"""

        def ran(*modes: str) -> bool:
            return any(self.mode_seconds.get(m, 0.0) > 0.0 for m in modes)

        out: dict[str, str] = {}
        tip = ""
        if not ran("teleop"):
            tip = "no teleop mode"
        elif not self.tip_tracking_samples:
            tip = "teleoperation never tracked the master"
        if tip:
            out["tip_tracking_error_max_m"] = out["tip_tracking_error_mean_m"] = tip
            out["tip_tracking_error_fk_max_m"] = tip
        elif not self.tip_tracking_fk_samples:
            out["tip_tracking_error_fk_max_m"] = "the target was never the snake's tip"
        if not ran("teleop", "nullspace"):  # the modes that hold the shaft at the RCM
            out["rcm_error_max_m"] = "no teleop or nullspace mode"
        if not ran("nullspace"):
            out["ee_drift_nullspace_max_m"] = "no nullspace mode"
        return out

    def contract(self) -> dict:
        """The JSON document of the CLI contract (plus the extras); a measure the run did not
        take (:meth:`not_measured`) is null, not the 0 it started at."""
        out = {k: v for k, v in self.__dict__.items()}
        out["mode_seconds"] = {m.value: self.mode_seconds.get(m.value, 0.0) for m in Mode}
        for k in self.not_measured():
            out[k] = None
        return out


def _angle(A: np.ndarray, B: np.ndarray) -> float:
    """The rotation angle [rad] between the orientations of poses ``A`` and ``B``."""
    c = 0.5 * (float(np.einsum("ij,ij->", A[:3, :3], B[:3, :3])) - 1.0)
    return math.acos(max(-1.0, min(1.0, c)))


def _se3_step_limit(
    T_from: np.ndarray, T_to: np.ndarray, max_dp: float, max_dr: float
) -> np.ndarray:
    """``T_to``, pulled back towards ``T_from`` so the step is ≤ max_dp [m] and ≤ max_dr [rad]."""
    out = np.empty((4, 4))
    if se3_translation_limit(T_from, T_to, max_dp, math.cos(max_dr), out) == 2:
        R = T_to[:3, :3] @ T_from[:3, :3].T  # turning faster than allowed
        w = pin.log3(R)
        out[:3, :3] = pin.exp3(w * (max_dr / float(np.linalg.norm(w)))) @ T_from[:3, :3]
    return out


#: gravity in the world frame of the placement (z up) [m/s²]; the simulator passes its scene's
GRAVITY = (0.0, 0.0, -9.81)
#: a contact warning is said again only after the force fell below this × the limit
CONTACT_REARM = 0.5
#: global positioning's anti-windup: the handle this far short of the admittance's pose
#: [m, rad] (a limit, a singular pose, the edge of the reach) moves the admittance to it
WINDUP_TOLERANCE = (5e-4, 5e-3)
#: how long [s] of motion at safety.tip_speed_max (and at the 2 rad/s turn limit) the mapped
#: goal may lead the commanded tip: a faster hand slips beyond it (5 mm and 0.2 rad at the
#: default 5 cm/s)
TIP_LEAD_TIME = 0.1
#: the commanded tip's turn limit [rad/s]
TIP_TURN_MAX = 2.0
#: a held arm measured farther than this from its command [rad] has been moved: the command
#: follows it (closer, it is a servo settling on its set-point, and the command stays)
ARM_FOLLOW_TOLERANCE = 1e-4
#: the damping of the dual-step IK's virtual chain (the snake's sections and the insertion) in
#: the loop: it starts below a manipulability of 1e-2 and reaches λ = 0.1.  The IK's own
#: defaults (1e-4, 0.05: what Fig. 6's micrometre accuracy is measured with) left the saddle
#: of the snake's reach, two sections on their limits (μ down to 2.8e-5), nearly undamped: a
#: still hand with 0.2 mm of tracker noise there drove the yaw sections 1.2 rad in 3 s, the
#: tip still.  Along the shipped scenarios μ stays at or above 2.6e-2: no damping there.
IK_VIRTUAL_DAMPING = DlsParams(mu0=1e-2, lambda_max=0.1)
#: the IK's tip this far [m, rad] from a command that has stood still (within as much) for
#: SETTLE_TIME [s] is stuck short of it (a saddle of the snake's reach, joints on their
#: limits): the command gives way to the reached tip instead of the IK chasing the rest
SETTLE_TOLERANCE = (1e-4, 2e-3)
SETTLE_TIME = 0.05
#: a hold that repeats with every re-engagement (a hand pushing on past the reach) is said at
#: most once per this many seconds [s] of loop time; the repeats between are counted
HOLD_REPEAT_QUIET = 1.0
#: a joint this close to a limit [rad] is on it (ArmIK clamps onto the limit itself)
LIMIT_EPS = 1e-9
#: the F/T samples one block read may return [s of samples at rates.ft]: a tick that comes this
#: late drops the oldest (and counts them)
FT_BLOCK_SECONDS = 0.1

#: after the master is switched to an instrument or the pedal pressed again, its grasper
#: follows the grip only once the grip's command comes within this [rad] of the grasper's
#: opening, or passes it (grip matching: the grip is absolute, unlike the clutched pose)
GRIP_MATCH_TOLERANCE = 0.05

#: a snake axis farther than this from the RCM when teleoperation starts moves the RCM onto it
RCM_RESET_TOLERANCE = 1e-6  # [m]; teleoperation itself keeps the axis within nanometres


def running_max(held: float, new: float) -> float:
    """The larger of a run's largest measure so far and a new one; NaN if either is.  The
    builtin ``max`` keeps its first argument against a NaN: a measure that failed (a broken
    observer, a pose that was not a number) left the summary where it was, and the run passed
    a criterion on the readings that had worked.  NaN is "not measured" to the criteria."""
    return new if new > held or new != new else held


def running_min(held: float, new: float) -> float:
    """:func:`running_max` for a smallest measure (a distance to a target)."""
    return new if new < held or new != new else held


def _check_rates(rates: Any, tick: float) -> None:
    """Each loop's period a whole number of ticks (and the admittance's step a whole fraction
    of one): rounded instead, an admittance step of 10 ms in 1 ms ticks ran 10× faster than
    time, and a 300 Hz master would have been read at 333 Hz."""

    def whole(x: float) -> bool:
        return round(x) >= 1 and abs(x - round(x)) <= 1e-6 * max(1.0, x)

    checks = (
        ("master", 1.0 / (rates.master * tick), "its period a whole number of ticks"),
        ("snake", 1.0 / (rates.snake * tick), "its period a whole number of ticks"),
        ("ik", rates.ik * tick, "a whole number of iterations per tick"),
        ("admittance_dt", tick / rates.admittance_dt, "a whole number of steps per tick"),
    )
    for key, ratio, want in checks:
        if not whole(ratio):
            value = getattr(rates, key)
            raise ConfigError(
                "teleop settings",
                f"rates.{key}",
                f"{value:g} does not fit the {tick * 1e3:g} ms tick of the clock (a scene's "
                f"physics.rate of {1.0 / tick:g} Hz) ({want})",
            )


class TeleopRuntime:
    """Runs the platform in the three pedal modes.

    Args:
        platform: The platform configuration.
        placement: Arm base, RCM, home.
        devices: The backends (sim or real — the runtime cannot tell).
        clock: :class:`~i2snake.runtime.clock.SimClock` or ``WallClock``; its tick is the arm
            period.
        settings: Mapping, gains, rates and safety limits.
        motor_map: Section angles ↔ capstan angles.
        observer: Ground truth for evaluation only (optional).
        recorder: An :class:`~i2snake.recording.mcap_log.Recorder` (optional).
        targets: Named points (world) whose closest approach by the tip is reported.
        motor_compensation: ``f(φ_desired, dt) -> φ_command`` applied to the snake motor
            set-points (e.g. the calibrated inverse deadband and gain).
        payload: ``(mass [kg], com [m, F/T frame])`` of what hangs on the sensor, whose
            weight every F/T sample has taken out at the sensor's (commanded) orientation;
            ``None``: the platform's ``mount.payload``.
        gravity: Gravity in the world [m/s²] (:data:`GRAVITY`; the simulator: its scene's).
    """

    def __init__(
        self,
        platform: Platform,
        placement: Placement,
        devices: BackendSet,
        clock: Clock,
        settings: TeleopSettings,
        motor_map: MotorMap,
        *,
        observer: Observer | None = None,
        recorder: Any = None,
        targets: dict[str, np.ndarray] | None = None,
        motor_compensation: Callable[[np.ndarray, float], np.ndarray] | None = None,
        payload: tuple[float, np.ndarray] | None = None,
        gravity: np.ndarray | tuple[float, float, float] = GRAVITY,
    ) -> None:
        self.platform, self.placement, self.dev, self.clock = platform, placement, devices, clock
        self.settings = s = settings
        self.motor_map = motor_map
        self.observer = observer
        self.recorder = recorder
        self.targets = {k: np.asarray(v, dtype=float) for k, v in (targets or {}).items()}
        self.motor_compensation = motor_compensation
        self.dt = clock.tick
        rates = s.rates
        _check_rates(rates, self.dt)
        self._master_every = max(1, round(1.0 / (rates.master * self.dt)))
        self._snake_every = max(1, round(1.0 / (rates.snake * self.dt)))
        self._ik_per_tick = max(1, round(rates.ik * self.dt))
        self._adm_steps = max(1, round(self.dt / rates.admittance_dt))
        # the F/T block bound: FT_BLOCK_SECONDS of samples at rates.ft (reads are at most a
        # master period apart; after a late tick the saturation check still sees every sample,
        # and the admittance integrates the tick's own), and room for the held one before it
        self._ft_max = max(16, math.ceil(FT_BLOCK_SECONDS * rates.ft), 2 * self._master_every)
        self._ft_t = np.empty(self._ft_max + 1)
        self._ft_w = np.empty((self._ft_max + 1, 6))  # F/T frame
        self._ft_world = np.empty((self._ft_max + 1, 6))  # world axes
        self._ft_base = np.empty((self._ft_max + 1, 3))  # force, arm-base axes
        # the payload's weight, taken out of every sample at the sensor's orientation: the
        # calibration's (``calibrate payload``) or the platform's ``mount.payload``
        pl = platform.mount.payload
        mass, com = payload if payload is not None else (pl.mass, pl.com)
        self.payload = (float(mass), np.array(com, dtype=float).reshape(3))
        self.gravity = np.array(gravity, dtype=float).reshape(3)
        self._mg_world = self.payload[0] * self.gravity
        self._camera_every = max(1, round(0.2 / self.dt))  # tip camera into the recording at 5 Hz

        pb = placement.arm_base
        self.T_world_base = homogeneous(rpy_matrix(pb.rpy), np.array(pb.xyz))
        self.T_base_world = np.linalg.inv(self.T_world_base)
        self.T_world_rcm = placement.rcm.frame()
        self._rcm_home = self.T_world_rcm[:3, 3].copy()  # the scene's RCM (the mouth)
        self._teleop_refused: str | None = None  # why teleoperation did not start
        self._windup_joint = ""  # the joint global positioning last stopped on (its limit)
        # the admittance's pose when global positioning last ended, and the arm command then
        # (a press on an arm that did not move since starts from it: _start_mode)
        self._global_left: tuple[np.ndarray, np.ndarray] | None = None
        self._windup_said: set[str] = set()  # speed / reach windups said in this push
        self._arm_tracking_hold = False  # an arm far from its command: held until a new pedal
        self._slip_said = False  # the master slipped (a hand faster than the tip), said once
        self._stuck: tuple[float, np.ndarray] | None = None  # since when, at what command
        self._ik_tip = np.eye(4)  # the tip pose of the IK state last checked
        self._settle_said = False  # the tip settled short of its command, said once a press
        self._contact_warned = False  # contact above safety.contact_force_max, said once
        self._contact_now: tuple[float, list[Any]] = (0.0, [])  # this tick's (max, contacts)
        # repeating holds: reason → (loop time last said, repeats not said since)
        self._repeats: dict[str, tuple[float, int]] = {}
        self._repeats_unsaid = 0  # hold repeats not said (counted in summary.holds)
        # one iiwa iteration per IK call: from the previous tick's solution Gauss–Newton leaves a
        # residual second order in the step (nanometres at these speeds; see the RCM errors)
        self.ik = DualStepIK(
            platform,
            self.T_world_base,
            self.T_world_rcm,
            DualStepParams(
                dt=self.dt / self._ik_per_tick, arm_iterations=1, virtual=IK_VIRTUAL_DAMPING
            ),
        )
        self.arm, self.snake = self.ik.arm, self.ik.snake
        self.handle_ik = ArmIK(self.arm, "handle", dt=self.dt)
        self.hold_ik = ArmIK(self.arm, "snake_base", dt=self.dt)
        from i2snake.control import AdmittanceParams

        self.admittance = Admittance(AdmittanceParams(dt=rates.admittance_dt))
        self.mapping = ClutchedMapping(
            scale=s.scale,
            rotation_scale=s.rotation_scale,
            R_monitor_tracker=np.array(s.R_monitor_tracker),
        )
        self.modes = ModeMachine()
        self.events: list[Event] = []
        # instruments: the master can be switched to either (its own IK, in the camera frame)
        self.instrument_names = [ch for ch, _ in instrument_prefixes(platform)][
            : len(devices.instruments)
        ]
        self.instrument_models = {
            n: InstrumentModel(platform.instrument, f"{n}_") for n in self.instrument_names
        }
        self.instrument_ik = {
            n: InstrumentIK(m, dt=self.dt) for n, m in self.instrument_models.items()
        }
        self.q_instr_cmd = {}
        self.grasp_cmd = dict.fromkeys(self.instrument_names, 0.0)
        #: the set-point each instrument last accepted (hinges and grasper): the next is at
        #: most its speed from it, and a refused one leaves the command here
        self._instr_sent: dict[str, np.ndarray | None] = {}
        self._instr_refused: set[str] = set()  # refusing since the last accepted command
        for n, dev in zip(self.instrument_names, devices.instruments, strict=True):
            q = np.asarray(dev.read().position, dtype=float)
            m = self.instrument_models[n]
            self.q_instr_cmd[n] = np.clip(q[:5], m.lower, m.upper)
            self._instr_sent[n] = None
            if len(q) == dev.dof == 6:  # the measured set-point, within the range
                self._instr_sent[n] = np.clip(q, dev.lower, dev.upper)
                self.grasp_cmd[n] = float(self._instr_sent[n][5])
        self.target = "snake"
        #: instruments whose grasper follows the grip in this press; the others wait for the
        #: grip to come to their opening (name → the grip's last command while it waits)
        self._grip_matched: set[str] = set()
        self._grip_waiting: dict[str, float] = {}
        self._grip_at_release: float | None = None  # the grip when teleoperation last ended
        self._grip_said: dict[str, tuple[float, int]] = {}  # waits said (_hold_repeating)
        # global positioning's limits said (_hold_repeating; kept across presses, so that a
        # pedal tapped at 50 Hz on a limit says it once a second, not at every press)
        self._limits_said: dict[str, tuple[float, int]] = {}
        self._grip_wait_said: set[str] = set()  # waiting, and said so

        # state: commands are continuous; they start at the measured configuration
        q_arm = self.dev.arm.read().position.copy()
        phi = self.dev.snake.read().position.copy()
        self.q_arm_cmd = q_arm
        self.q_snake_cmd = np.clip(
            self.motor_map.sections_from_motors(phi), self.snake.lower, self.snake.upper
        )
        self.phi_cmd = phi
        self.state = self.ik.initial_state(self.q_arm_cmd, self.q_snake_cmd)
        self.T_tip_des: np.ndarray | None = None
        self.nullspace: CollisionPrevention | None = None
        self.master_T: np.ndarray | None = None
        self.master_t = -math.inf
        self.master_stale = False
        self.held = False
        self._ticks = 0
        self._tip_ref: np.ndarray | None = None
        self._rcm_ref: np.ndarray | None = None  # the shaft's pivot when collision prevention began
        self._elbow0 = self._elbow()
        self._base0 = self._snake_base_pose_cmd()[:3, 3]
        self._err_sum = 0.0
        self._err_n = 0
        self._fk_n = 0
        #: the mapping took a master sample since it engaged (the tip tracking error is
        #: measured from then on: a master clutched out at every sample never moved the tip)
        self._followed = False
        self.summary = Summary()
        if observer is None:  # the robot, the emulated devices: nothing senses a contact there
            # (it read 0.0, and a run through the emulators passed a 2 N contact criterion)
            self.summary.contact_force_max_n = math.nan
        self._pending_master_t: float | None = None
        self._last_pedals: frozenset = frozenset()
        self._goal: np.ndarray | None = None
        self._grip: float | None = None
        self._arm_refused = False
        self._ft_stale = False
        self._ft_saturated = False
        # the newest sample before this tick's block, held until the block's first (t, F/T
        # frame), and the newest of all
        self._ft_held: tuple[float, np.ndarray, bool] | None = None
        self._ft_last: tuple[float, np.ndarray, bool] | None = None
        self._ft_since_record = [0, 0, 0]  # samples, dropped, lost since the last /wrench
        #: with ``settings.record_ft_samples``: (loop times, wrenches, flags) of every block
        #: read since the last /wrench_samples message
        self._ft_samples: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._ft_clock_offset: float | None = None  # loop clock − F/T clock [s]
        self._ft_range: tuple[Any, np.ndarray, np.ndarray] = (None, np.zeros(3), np.zeros(3))
        self._predict_snake: Callable[[float], np.ndarray] | None = None
        #: the sections the motors were last sent, when that was a cycle ahead of the command
        #: (the snake lead): a hold or a new mode starts there (see _adopt_the_snake_lead)
        self._snake_led: np.ndarray | None = None
        self.warm_up()
        self._drain_ft()

    @classmethod
    def preload(
        cls,
        platform: Platform,
        placement: Placement,
        settings: TeleopSettings,
        motor_map: MotorMap,
        tick: float,
        instruments: int = 2,
    ) -> None:
        """Load the compiled kernels (:meth:`warm_up`) before any device is opened: a runtime
        on stand-in devices at the home configuration, used once and dropped.  Where numba's
        cache is cold (the first run after installing) this compiles for seconds, holding the
        interpreter: done while drivers run, their threads would miss their deadlines (a lost
        CANopen heartbeat stops the drives)."""
        from types import SimpleNamespace

        def joints(q: np.ndarray, dof: int, period: float = 0.01) -> Any:
            return SimpleNamespace(
                read=lambda: SimpleNamespace(position=q.copy()),
                dof=dof,
                lower=np.full(dof, -10.0),
                upper=np.full(dof, 10.0),
                velocity_limit=np.full(dof, 10.0),
                command_period=period,
            )

        phi = np.asarray(motor_map.motors_from_sections(np.zeros(7)), dtype=float)
        stand_ins = SimpleNamespace(
            arm=joints(np.array(placement.arm_home, dtype=float), 7),
            snake=joints(phi, len(phi)),
            instruments=[joints(np.zeros(6), 6) for _ in range(instruments)],
            force_sensor=SimpleNamespace(
                read_block=lambda n: WrenchBlock(np.zeros(0), np.zeros((0, 6)), np.zeros(0, bool))
            ),
        )
        cls(platform, placement, stand_ins, SimpleNamespace(tick=tick), settings, motor_map)

    def warm_up(self) -> None:
        """Run, once and on copies, what each mode computes, so that no tick pays for loading
        the compiled kernels (numba loads each from its cache at its first call: 20–50 ms at
        the first tick of a mode, dozens of missed 1 kHz deadlines on the robot).  No device is
        read or commanded, and the runtime's state is left as it was."""
        import copy

        q_arm, q_snake, z3 = self.q_arm_cmd.copy(), self.q_snake_cmd.copy(), np.zeros(3)
        # global positioning: the handle wrench, admittance, the handle IK
        T_ft = self.arm.frame_pose(q_arm, "ft_sensor")
        w6, w6_world, f3 = np.zeros((2, 6)), np.empty((2, 6)), np.empty((2, 3))
        handle_wrenches(self.T_world_base, T_ft, self.T_base_world, w6, 2, z3, z3, w6_world, f3)
        t2 = np.array([0.0, 1e-4])
        held_mean(t2, 2, 1e-3, self.settings.rates.admittance_dt, self._adm_steps, f3, z3.copy())
        first_beyond_range(w6, 0, 2, np.zeros(2, dtype=bool), np.ones(3), np.ones(3))
        adm = copy.deepcopy(self.admittance)
        adm.reset(self.T_world_base @ self.arm.frame_pose(q_arm, "handle"))
        adm.step(np.zeros(6), self._adm_steps)
        adm.step_samples(t2, w6, 1e-3, self._adm_steps)
        self.handle_ik.step(q_arm, self.T_base_world @ adm.pose)
        # teleoperation: clutch and mapping, the dual-step IK and its snake predictor, the
        # instruments' IK
        st = self.ik.initial_state(q_arm, q_snake)
        T_tip = self.T_world_base @ self.arm.frame_pose(q_arm, "snake_base")
        T_tip = T_tip @ self.snake.frame_pose(q_snake, "tip")
        mapping = copy.deepcopy(self.mapping)
        mapping.engage(np.eye(4), self._camera_pose_cmd(), T_tip)
        goal = mapping.target(np.eye(4))
        T_step = _se3_step_limit(T_tip, goal, 1e-4, 1e-3)
        st = self.ik.step(st, T_step)
        self.ik.rcm_error(st)
        self.ik.snake_step(st, T_step)
        for name, ik in self.instrument_ik.items():
            T_exit = np.linalg.inv(self._exit_pose_cmd(name)) @ T_tip
            ik.step(self.q_instr_cmd[name].copy(), T_exit[:3, 3], T_exit[:3, 2])
            grasper_command(0.0, self.platform.instrument.grasper_limits)
        # collision prevention: Eq. 16's map and one null-space step
        T_fm = elbow_force_map(self.hold_ik, q_arm, 2)
        ns = CollisionPrevention(
            self.hold_ik,
            T_fm,
            self.settings.nullspace_gain,
            deadband=self.settings.nullspace_deadband,
        )
        ns.start(q_arm)
        ns.step(q_arm, z3, self.dt)
        a = self.arm
        limit_step(q_arm, q_arm, a.lower, a.upper, a.velocity_limit, 1.0, np.empty(len(q_arm)))
        # the motor and instrument set-points, the F/T range check, the evaluation's distances
        sm = self.dev.snake
        phi = self.phi_cmd.copy()
        clip_rate_range(
            phi, phi, sm.velocity_limit, sm.command_period, sm.lower, sm.upper, np.empty(sm.dof)
        )
        for name, dev in zip(self.instrument_names, self.dev.instruments, strict=True):
            q_i = self.q_instr_cmd[name]
            if len(q_i) + 1 == dev.dof:
                append_clipped(q_i, 0.0, dev.lower, dev.upper, np.empty(dev.dof))
        T_elbow, T_sb = self.arm.frame_poses(q_arm, ("lbr_iiwa_link_5", "snake_base"))
        world_distance(self.T_world_base, T_elbow[:3, 3], self._elbow0)
        world_distance(self.T_world_base, T_sb[:3, 3], self._base0)
        distance3(T_tip[:3, 3], T_tip[:3, 3].copy())
        distance3(T_tip[:3, 3], T_step[:3, 3])
        rcm_distance(T_tip, T_tip[:3, 3])  # (teleop's RCM error: a column of the RCM frame)
        rcm_distance(T_tip, T_tip[:3, 3].copy())  # (collision prevention's: a pivot point)
        warm_up_checks()  # the backends' shared checks

    # -- helpers -----------------------------------------------------------------------------
    def _event(self, kind: str, text: str) -> None:
        ev = Event(self.clock.now(), kind, text)
        self.events.append(ev)
        log.info("%.3f s %s: %s", ev.t, kind, text)
        if self.recorder is not None:
            self.recorder.write("/events", ev.t, {"kind": kind, "text": text})

    def _hold_repeating(
        self,
        reason: str,
        text: str,
        kind: str = "hold",
        said: dict[str, tuple[float, int]] | None = None,
    ) -> bool:
        """An event that repeats while its cause lasts (a target out of reach: the mapping
        re-engages, the hand pushes on, the IK holds again, every 60 ms; a grip waiting at a
        pedal tapped at 50 Hz): said at most once per :data:`HOLD_REPEAT_QUIET` for each
        ``reason``, with how many times it came unsaid since (holds among them counted in
        ``summary.holds``).  Said every time, a hand pushing past the reach for 1.6 s wrote
        27 events, 1000 in a minute.  ``said`` keeps when each reason was last said (default
        the holds', which a new press clears).  Returns whether it was said."""
        said = self._repeats if said is None else said
        now = self.clock.now()
        last = said.get(reason)
        if last is not None and now - last[0] < HOLD_REPEAT_QUIET:
            said[reason] = (last[0], last[1] + 1)
            if kind == "hold":
                self._repeats_unsaid += 1
            return False
        if last is not None and last[1]:
            text += f" (and {last[1]} times more in the {now - last[0]:.1f} s before)"
        said[reason] = (now, 0)
        self._event(kind, text)
        return True

    def _keep_within_reach(
        self, q_old: np.ndarray, q_new: np.ndarray, T_base_des: np.ndarray
    ) -> None:
        """Global positioning's anti-windup: the admittance never runs on past where the arm
        can take the handle.

        * Handle more than :data:`WINDUP_TOLERANCE` short of the admittance's pose (a joint
          on its position or speed limit, a singular pose, the edge of the reach): the
          admittance gives way along its own motion to where the handle got to, at the speed
          it got there with (:meth:`_give_way`).  Without it the admittance ran on, 11 mm past a joint
          limit, 0.46–0.91 m past the reach after a 3 N push for 3 s, and after the hand let go
          the IK went on chasing it: 0.12 rad of creep at a limit, 1.24 rad of arm motion at
          the edge of the reach, nobody at the handle.
        * Admittance at rest (the hand let go, the stick rule stopped it): placed where the
          handle is, so that the IK holds the arm instead of creeping after a pose it cannot
          reach.

        One event per joint limit reached, one per push (until the admittance rests) for a
        speed limit or the reach."""
        a = self.arm
        adm = self.admittance
        T = a.frame_pose(q_new, "handle")
        if adm.at_rest:
            adm.place(self.T_world_base @ T)
            self._windup_said.clear()
            return
        at_limit = (q_new <= a.lower + LIMIT_EPS) | (q_new >= a.upper - LIMIT_EPS)
        if not at_limit.any():
            self._windup_joint = ""
        dp = float(np.linalg.norm(T[:3, 3] - T_base_des[:3, 3]))
        dr = float(np.linalg.norm(pin.log3(T[:3, :3].T @ T_base_des[:3, :3])))
        tol_p, tol_r = WINDUP_TOLERANCE
        if dp <= tol_p and dr <= tol_r:
            return
        self._give_way(a.frame_pose(q_old, "handle"), T)
        short = f"{dp * 1e3:.2f} mm, {dr * 1e3:.2f} mrad short of the admittance"
        if at_limit.any():
            joint = a.joint_names[int(np.flatnonzero(at_limit)[0])]
            if joint != self._windup_joint:  # once per limit reached, not every tick on it
                self._windup_joint = joint
                self._hold_repeating(
                    joint,
                    f"global positioning: {joint} on its limit; the handle goes no further "
                    f"that way ({short})",
                    kind="limit",
                    said=self._limits_said,
                )
            return
        fast = np.abs(q_new - q_old) >= (1.0 - 1e-6) * a.velocity_limit * self.dt
        kind = "speed" if fast.any() else "reach"
        if kind in self._windup_said:
            return
        self._windup_said.add(kind)
        if fast.any():
            joint = a.joint_names[int(np.flatnonzero(fast)[0])]
            text = f"{joint} at its speed limit; the handle lags the push ({short})"
        else:
            mu = self.handle_ik.last_manipulability
            text = (
                "the arm can take the handle no further that way: a singular pose or the edge "
                f"of its reach (manipulability {mu:.2g}; {short})"
            )
        self._hold_repeating(
            kind, f"global positioning: {text}", kind="limit", said=self._limits_said
        )

    def _give_way(self, T_old: np.ndarray, T_new: np.ndarray) -> None:
        """The admittance gives up the motion it made that the arm could not follow, and
        only that: along its own velocity (and angular velocity) it goes back to where the
        handle got to, at the speed the handle got there with (between 0 and its own); across
        it, and in any motion it was not making, it stays.  Adopting the reached pose whole
        adopted the IK's trade-offs at a limit (position given up for orientation, or the
        reverse) as if the hand had asked for them: a pure twist on a joint limit moved the
        handle 0.13–0.66 m sideways, and it coasted on after the release."""
        adm = self.admittance
        T_adm = adm.pose
        R = self.T_world_base[:3, :3]
        p_new = (self.T_world_base @ T_new)[:3, 3]
        R_new = R @ T_new[:3, :3]
        v_got = R @ (T_new[:3, 3] - T_old[:3, 3]) / self.dt
        w_got = R @ pin.log3(T_new[:3, :3] @ T_old[:3, :3].T) / self.dt
        v, w = adm.velocity, adm.angular_velocity
        out = T_adm.copy()
        speed = float(np.linalg.norm(v))
        if speed > 0.0:
            u = v / speed
            out[:3, 3] = T_adm[:3, 3] + u * float(u @ (p_new - T_adm[:3, 3]))
            v = u * min(max(float(u @ v_got), 0.0), speed)
        rate = float(np.linalg.norm(w))
        if rate > 0.0:
            n = w / rate
            behind = float(n @ pin.log3(R_new @ T_adm[:3, :3].T))
            out[:3, :3] = pin.exp3(n * behind) @ T_adm[:3, :3]
            w = n * min(max(float(n @ w_got), 0.0), rate)
        adm.place(out, v, w)

    def _elbow(self) -> np.ndarray:
        return (self.T_world_base @ np.append(self.arm.elbow_position(self.q_arm_cmd), 1.0))[:3]

    def _snake_base_pose_cmd(self) -> np.ndarray:
        return self.T_world_base @ self.arm.frame_pose(self.q_arm_cmd, "snake_base")

    def _tip_pose_cmd(self) -> np.ndarray:
        return self._snake_base_pose_cmd() @ self.snake.frame_pose(self.q_snake_cmd, "tip")

    def _camera_pose_cmd(self) -> np.ndarray:
        return self._snake_base_pose_cmd() @ self.snake.frame_pose(self.q_snake_cmd, "camera")

    def set_target(self, target: str) -> None:
        """Switch what the master drives: ``snake`` or an instrument's name (clutches)."""
        valid = ["snake", *self.instrument_names]
        if target not in valid:
            from i2snake.errors import NameNotFound

            raise NameNotFound("teleoperation target", target, valid)
        if target == self.target:
            return
        self.target = target
        self.mapping.release()
        self._goal = None
        self._unmatch_grip()
        self._event("target", f"master drives {target}")

    def _unmatch_grip(self) -> None:
        """A new press or another instrument: each grasper waits for the grip again."""
        self._grip_matched.clear()
        self._grip_waiting.clear()

    def _grip_matches(self, name: str, want: float) -> bool:
        """Whether ``name``'s grasper follows the grip's command ``want`` [rad]: once, after
        a target switch or a new press, the grip has come within
        :data:`GRIP_MATCH_TOLERANCE` of the grasper's opening or passed it.  Unlike the pose,
        which is clutched, the grip is absolute: taken at once, an open grip switched to an
        instrument closed on tissue opened its grasper 0 → 0.6 rad (and a grip opened while
        the pedal was up opened it at the press), nothing at the master moving."""
        if name in self._grip_matched:
            return True
        jaw = self.grasp_cmd[name]
        prev = self._grip_waiting.get(name)
        if abs(want - jaw) <= GRIP_MATCH_TOLERANCE or (
            prev is not None and (want - jaw) * (prev - jaw) <= 0.0
        ):
            self._grip_matched.add(name)
            if name in self._grip_wait_said:  # (a wait said is ended in words too)
                self._grip_wait_said.discard(name)
                self._event("grip", f"{name}'s grasper follows the grip from {jaw:.2f} rad")
            self._grip_waiting.pop(name, None)
            return True
        if prev is None and self._hold_repeating(  # (once a second: a pedal tapped at 50 Hz)
            name,
            f"{name}'s grasper holds at {jaw:.2f} rad until the grip ({want:.2f} rad) comes to it",
            kind="grip",
            said=self._grip_said,  # (kept across presses, unlike the holds')
        ):
            self._grip_wait_said.add(name)
        self._grip_waiting[name] = want
        return False

    def _exit_pose_cmd(self, name: str) -> np.ndarray:
        return self._snake_base_pose_cmd() @ self.snake.frame_pose(
            self.q_snake_cmd, f"channel_{name}"
        )

    def _instrument_tip_cmd(self, name: str) -> np.ndarray:
        return self._exit_pose_cmd(name) @ self.instrument_models[name].tip_pose(
            self.q_instr_cmd[name]
        )

    def _target_pose_cmd(self) -> np.ndarray:
        """The commanded pose of whatever the master drives."""
        return (
            self._tip_pose_cmd()
            if self.target == "snake"
            else self._instrument_tip_cmd(self.target)
        )

    # -- mode transitions --------------------------------------------------------------------
    def _on_mode_change(self, previous: Mode, current: Mode) -> None:
        """Hold still and clutch: the next mode starts from the commanded configuration."""
        if previous is Mode.NULLSPACE and self._tip_ref is not None:
            # the episode's end is measured too: a pedal pressed for less than the 10 ms
            # between evaluations was never measured, and its drift read 0, a pass
            self._nullspace_drift_now()
        self.mapping.release()
        self._goal = None
        self.T_tip_des = None
        self.nullspace = None
        self._teleop_refused = None
        self._tip_ref = self._rcm_ref = None
        self._event("mode", f"{previous.value} → {current.value}")
        self._arm_tracking_hold = False  # a new pedal: the platform may move again
        self._slip_said = False
        self._settle_said = False
        self._stuck = None
        self._adopt_the_snake_lead()  # (before the new mode takes its references)
        self._windup_said.clear()  # a new press: its limits and repeats said afresh
        self._windup_joint = ""
        self._repeats.clear()
        if previous is Mode.GLOBAL:
            self._global_left = (self.admittance.pose.copy(), self.q_arm_cmd.copy())
        if previous is Mode.TELEOP:
            self._grip_at_release = self._grip
        elif current is Mode.TELEOP:  # a grip moved while clutched waits to match again
            g0, g = self._grip_at_release, self._grip
            if g0 is None or g is None or not abs(g - g0) <= GRIP_MATCH_TOLERANCE:
                self._unmatch_grip()
            self._grip_waiting.clear()  # (a pass while clutched is not a match)
        self._start_mode(current)

    def _start_mode(self, current: Mode) -> None:
        """Start ``current`` from the commanded configuration (after a mode change, and after
        the arm accepts commands again: from where it stands)."""
        self.mapping.release()
        self._goal = None
        if current is Mode.GLOBAL:
            self.admittance.reset(self._global_start())
        elif current is Mode.TELEOP:
            self._teleop_refused = self._rcm_on_the_shaft()
            self.state = self.ik.initial_state(self.q_arm_cmd, self.q_snake_cmd)
            self.T_tip_des = self._target_pose_cmd()
            if self._teleop_refused is not None:
                self._event("hold", self._teleop_refused)
            elif self.master_T is not None and not self.master_stale:
                self.mapping.engage(self.master_T, self._camera_pose_cmd(), self.T_tip_des)
                self._followed = False
        elif current is Mode.NULLSPACE:
            T_fm = elbow_force_map(self.hold_ik, self.q_arm_cmd, 2)
            self.nullspace = CollisionPrevention(
                self.hold_ik,
                T_fm,
                self.settings.nullspace_gain,
                deadband=self.settings.nullspace_deadband,
            )
            self.nullspace.start(self.q_arm_cmd)
            self._tip_ref = self._observed_tip()[:3, 3]
            T_base = self._observed_base()  # the shaft's point nearest the RCM
            o, z = T_base[:3, 3], T_base[:3, 2]
            self._rcm_ref = o + z * float((self.T_world_rcm[:3, 3] - o) @ z)

    def _global_start(self) -> np.ndarray:
        """Where a press of the global pedal starts the admittance (at rest): where the last
        global positioning left it, if the arm's command has not moved since; otherwise at the
        handle.  Within :data:`WINDUP_TOLERANCE` the two differ by what the IK could not reach
        (a twist on a joint limit: position traded for orientation), and restarting at the
        handle took that trade for the hand's wish at every press: a global pedal tapped every
        20 ms (or a bouncing contact) with the twist held walked the handle 4.1 mm in 1.2 s
        (0.05 mm with the pedal held down).  The admittance, if it is at rest, is placed at the
        handle anyway at the first tick (:meth:`_keep_within_reach`)."""
        left = self._global_left
        if left is not None and np.array_equal(left[1], self.q_arm_cmd):
            return left[0]
        return self.T_world_base @ self.arm.frame_pose(self.q_arm_cmd, "handle")

    def _rcm_on_the_shaft(self) -> str | None:
        """Teleoperation pivots about a point on the snake's axis: after a global positioning
        that moved the axis off the RCM (the surgeon placed the snake, its orientation sets
        the insertion direction), the RCM moves to the axis point nearest to the scene's RCM
        (the mouth) — if that is within ``safety.rcm_shift_max`` of it; otherwise teleoperation
        does not start (the reason is returned).  Without this the dual-step IK slid the whole
        platform sideways back onto the old line."""
        T_sb = self.T_world_base @ self.arm.frame_pose(self.q_arm_cmd, "snake_base")
        p_rcm = self.T_world_rcm[:3, 3]
        if rcm_distance(T_sb, p_rcm) <= RCM_RESET_TOLERANCE:  # on it (teleop kept it there)
            return None
        z, o = T_sb[:3, 2], T_sb[:3, 3]
        home = self._rcm_home
        p_new = o + z * float((home - o) @ z)
        mouth = distance3(p_new, home)
        limit = self.settings.safety.rcm_shift_max
        if mouth > limit:
            return (
                f"the snake's axis passes {mouth * 1e3:.1f} mm from the scene's RCM (limit "
                f"{limit * 1e3:.1f} mm): bring it to the mouth in global positioning"
            )
        moved = distance3(p_new, p_rcm)
        T = self.T_world_rcm.copy()
        T[:3, 3] = p_new
        self.T_world_rcm = T
        self.ik.set_rcm(T)
        mouth = distance3(p_new, self._rcm_home)
        self._event(
            "rcm",
            f"the RCM moves {moved * 1e3:.1f} mm onto the snake's axis "
            f"({mouth * 1e3:.1f} mm from the scene's RCM)",
        )
        return None

    def _observed_tip(self) -> np.ndarray:
        if self.observer is not None:
            return self.observer.tip_pose()
        return self._measured_tip_fk()

    def _measured_tip_fk(self) -> np.ndarray:
        """The tip from the measured arm joints and snake motors (forward kinematics)."""
        q_arm = self.dev.arm.read().position
        q_snake = self.motor_map.sections_from_motors(self.dev.snake.read().position)
        return (
            self.T_world_base
            @ self.arm.frame_pose(q_arm, "snake_base")
            @ self.snake.frame_pose(q_snake, "tip")
        )

    def _observed_link(self, link: str) -> np.ndarray:
        if self.observer is not None and hasattr(self.observer, "link_pose"):
            return self.observer.link_pose(link)
        name = link[: -len("_tip")]
        q = self.dev.instruments[self.instrument_names.index(name)].read().position[:5]
        return self._exit_pose_cmd(name) @ self.instrument_models[name].tip_pose(q)

    def _observed_base(self) -> np.ndarray:
        if self.observer is not None:
            return self.observer.snake_base_pose()
        return self.T_world_base @ self.arm.frame_pose(self.dev.arm.read().position, "snake_base")

    # -- one tick ------------------------------------------------------------------------------
    def tick(self) -> None:
        """One arm period of the loop (see the module docstring)."""
        t = self.clock.now()
        k = self._ticks
        self._ticks += 1
        # pedals (event-driven: read every tick, act on a change)
        pedals = self.dev.pedals.read()
        change = self.modes.update(t, pedals.held)
        if self.recorder is not None and (k == 0 or pedals.held != self._last_pedals):
            self.recorder.write("/pedals", t, {"held": sorted(p.value for p in pedals.held)})
        self._last_pedals = pedals.held
        if change is not None:
            self._on_mode_change(change.previous, change.current)
        mode = self.modes.mode

        # master at its rate
        if k % self._master_every == 0:
            try:
                sample = self.dev.master.read()
                engaged = self.mapping.engaged
                self._check_master_step(sample.T_tracker_master, sample.t)
                if engaged and self.mapping.engaged and not self.master_stale:
                    self._followed = True
                self.master_T = sample.T_tracker_master
                self.master_t = sample.t
                self._grip = sample.grip
                if self.master_stale:
                    self._event("master", "master data fresh again")
                self.master_stale = False
                self._pending_master_t = sample.t
                self._goal = None  # a new sample: the mapped target is recomputed once
                if self.recorder is not None:
                    self.recorder.write(
                        "/master",
                        t,
                        {"T_tracker_master": sample.T_tracker_master, "grip": sample.grip},
                    )
            except StaleData as exc:
                if not self.master_stale:
                    self._event("hold", f"stale master: {exc}")
                self.master_stale = True
        if mode is Mode.TELEOP and self.master_stale and self.mapping.engaged:
            self.mapping.release()  # clutch out; re-engage when fresh data arrives
        if (
            mode is Mode.TELEOP
            and not self.master_stale
            and not self.mapping.engaged
            and self.master_T is not None
            and self._teleop_refused is None
            and not (self._arm_refused or self._arm_tracking_hold)  # (held: clutched)
        ):
            self.T_tip_des = self._target_pose_cmd()
            self.state = self.ik.initial_state(self.q_arm_cmd, self.q_snake_cmd)
            self.mapping.engage(self.master_T, self._camera_pose_cmd(), self.T_tip_des)
            self._followed = False
            self._goal = None

        # the handle's wrench: every F/T sample since the last read — every tick in the
        # hands-on modes, which integrate them, and every master period in the others (which
        # only record the newest; a period's samples are within the block's bound)
        needs_ft = mode is Mode.GLOBAL or mode is Mode.NULLSPACE
        block = None
        if needs_ft or k % self._master_every == 0:
            block = self._read_ft(mode, t)
        if self.recorder is not None and k % self._master_every == 0 and block is not None:
            n_rec, dropped, lost = self._ft_since_record
            self._ft_since_record = [0, 0, 0]
            _, w_newest, sat_newest = self._ft_last or (0.0, np.zeros(6), False)
            self.recorder.write(
                "/wrench",
                t,
                {
                    "force_n": w_newest[:3],
                    "torque_nm": w_newest[3:],
                    "saturated": bool(sat_newest),
                    # the stream since the previous /wrench message (10 ms: 80 at 8 kHz)
                    "samples": n_rec,
                    "dropped": dropped,
                    "lost": lost,
                },
            )
            if self.settings.record_ft_samples:
                self._write_ft_samples(t)
        m = 0  # rows of this tick's samples (the held one first), in the F/T frame
        if needs_ft and block is not None:
            m = self._stack_ft(block)
            # the samples in world axes (admittance) and their force in arm-base axes (Eq. 16)
            handle_wrenches(
                self.T_world_base,
                self.arm.frame_pose(self.q_arm_cmd, "ft_sensor"),
                self.T_base_world,
                self._ft_w,
                m,
                self._mg_world,
                self.payload[1],
                self._ft_world,
                self._ft_base,
            )

        s = self.settings.safety
        held = self._arm_refused or self._arm_tracking_hold
        tracking = not held and k % self._master_every == 0
        q_measured = self._measured_arm() if held or tracking else None
        if tracking and q_measured is not None:
            held = self._check_tracking(q_measured, s.arm_tracking_max)
        if held and q_measured is not None:  # the controller holds it, or it does not follow
            self._follow_the_held_arm(q_measured)
        new_arm = self.q_arm_cmd
        new_snake = self.q_snake_cmd
        self._predict_snake = None
        if needs_ft and block is not None:
            self._check_saturation(block, m, mode)
        if held:
            pass  # held: nothing moves, nothing integrates (until it accepts / a new pedal)
        elif (mode is Mode.GLOBAL or mode is Mode.NULLSPACE) and (
            block is None or self._ft_saturated or m == 0
        ):
            pass  # hold: a stale or saturated reading is never integrated (nor no reading)
        elif mode is Mode.GLOBAL:
            if block.complete:  # each 50 µs step takes the newest sample at or before it
                # (the steps end at the newest sample, not at the read: behind a link's
                # latency, or 7 records to a datagram, the ticks still tile the stream)
                self.admittance.step_samples(
                    self._ft_t[:m], self._ft_world[:m], self._ft_t[m - 1], self._adm_steps
                )
            else:  # a sensor that knows only its newest sample: held over the tick
                self.admittance.step(self._ft_world[m - 1], self._adm_steps)
            T_des = self.T_base_world @ self.admittance.pose
            new_arm = self.handle_ik.step(self.q_arm_cmd, T_des)
            self._keep_within_reach(self.q_arm_cmd, new_arm, T_des)
        elif (
            mode is Mode.TELEOP
            and self.mapping.engaged
            and self.T_tip_des is not None
            and self.master_T is not None
        ):
            if self._goal is None:
                self._goal = self._goal_within_lead(self.mapping.target(self.master_T))
            goal = self._goal
            self.T_tip_des = _se3_step_limit(
                self.T_tip_des, goal, s.tip_speed_max * self.dt, TIP_TURN_MAX * self.dt
            )
            if self.target == "snake":
                st = self.state
                for _ in range(self._ik_per_tick):
                    st = self.ik.step(st, self.T_tip_des)
                why = self._ik_hold_reason(st)  # every tick: a state not checked is not taken
                if why is not None:  # the IK's state is not taken: the platform holds
                    self._hold_repeating(why.split(":")[0], why)
                    self.mapping.release()  # re-engages from the commanded pose
                else:
                    self.state = st
                    new_arm, new_snake = st.q_arm, st.q_snake
                    self._settle_where_stuck(self._ik_tip)
                    if k % self._snake_every == 0:
                        # (self._goal: a settle just above may have moved it to the tip)
                        self._predict_snake = self._snake_predictor(st, self._goal)
            else:  # an instrument: its tip position and pointing axis, in its channel-exit frame
                name = self.target
                T_exit_des = np.linalg.inv(self._exit_pose_cmd(name)) @ self.T_tip_des
                q_new = self.instrument_ik[name].step(
                    self.q_instr_cmd[name], T_exit_des[:3, 3], T_exit_des[:3, 2]
                )
                why = self._instrument_hold_reason(name, q_new, T_exit_des)
                if why is not None:  # the instrument keeps its joints
                    self._hold_repeating(f"{name}: {why.split(':')[0]}", why)
                    self.mapping.release()  # re-engages from the commanded pose
                else:
                    self.q_instr_cmd[name] = q_new
                    if self._grip is not None:
                        want = grasper_command(self._grip, self.platform.instrument.grasper_limits)
                        if self._grip_matches(name, want):
                            self.grasp_cmd[name] = want
        elif mode is Mode.NULLSPACE and self.nullspace is not None:
            # Eq. 16 over the tick: the mean of the held samples over its admittance steps
            f_base = np.empty(3)
            if block.complete:
                held_mean(
                    self._ft_t,
                    m,
                    self._ft_t[m - 1],
                    self.settings.rates.admittance_dt,
                    self._adm_steps,
                    self._ft_base,
                    f_base,
                )
            else:
                f_base[:] = self._ft_base[m - 1]
            new_arm = self.nullspace.step(self.q_arm_cmd, f_base, self.dt)

        # safety: positions and speeds within limits (the backend would refuse otherwise)
        new_arm = self._limit(
            new_arm,
            self.q_arm_cmd,
            self.arm.lower,
            self.arm.upper,
            self.arm.velocity_limit,
            self.dt,
        )
        q_arm_prev = self.q_arm_cmd
        self.q_arm_cmd = new_arm
        accepted_again = False
        try:
            self.dev.arm.command(self.q_arm_cmd)
            accepted_again, self._arm_refused = self._arm_refused, False
        except BackendError as exc:
            # e.g. FRI quality below GOOD: the controller holds the arm, so the whole platform
            # holds — the command follows the arm where it is held (_follow_the_held_arm), the
            # snake keeps its joints and the master is clutched; when the arm accepts commands
            # again the mode starts afresh from there
            if not self._arm_refused:
                self._event("hold", f"arm refused the command: {exc}")
                if mode is Mode.GLOBAL:  # the admittance restarts at rest where the arm is held
                    self._reset_admittance(q_arm_prev)
            self._arm_refused = True
            self.q_arm_cmd = q_arm_prev
            new_snake = self.q_snake_cmd
            self._predict_snake = None
            self.mapping.release()
        except I2SnakeError as exc:
            self.summary.limit_violations += 1
            self._event("limit", str(exc))
        if accepted_again:  # (outside the try: what the restart raises is not the arm's)
            self._event(
                "arm", "the arm accepts commands again; the run goes on from where it stands"
            )
            if not self._arm_tracking_hold:
                self._start_mode(mode)  # from the measured pose it was just commanded to
        if k % self._snake_every == 0:
            q = self._limit(
                new_snake,
                self.q_snake_cmd,
                self.snake.lower,
                self.snake.upper,
                self.snake.velocity_limit,
                self.dt * self._snake_every,
            )
            # the drives hold each set-point for a whole cycle (position mode): send the one
            # for the end of the coming cycle, extrapolated from the IK's last cycle (a velocity
            # feed-forward; zero when the commanded sections stand still, so a hold is exact)
            q_send = q
            lead = self.settings.snake_lead
            if lead > 0.0 and self._predict_snake is not None:
                q_send = np.minimum(
                    np.maximum(
                        self._predict_snake(lead * self.dt * self._snake_every), self.snake.lower
                    ),
                    self.snake.upper,
                )
            elif self._snake_led is not None:  # held with the motors sent ahead: hold there
                self._adopt_the_snake_lead()
                q = q_send = self.q_snake_cmd
                if mode is Mode.TELEOP:  # the master re-engages from there
                    self.mapping.release()
                    self._goal = None
            self.q_snake_cmd = q
            phi = self.motor_map.motors_from_sections(q_send)
            if self.motor_compensation is not None:  # calibrated backlash/gain (issue 7)
                phi = self.motor_compensation(phi, self.dt * self._snake_every)
            sm = self.dev.snake
            # at most the motors' speed from the last set-point, and within their range
            phi = np.asarray(phi, dtype=float)
            if phi.shape != self.phi_cmd.shape:
                raise InvalidInput(f"snake motor set-points: expected {sm.dof}, got {phi.shape}")
            phi_send = np.empty(sm.dof)
            clip_rate_range(
                phi,
                self.phi_cmd,
                sm.velocity_limit,
                sm.command_period,
                sm.lower,
                sm.upper,
                phi_send,
            )
            try:
                sm.command(phi_send)
                self.phi_cmd = phi_send
                self._snake_led = q_send.copy() if q_send is not q else None
                if self._pending_master_t is not None and mode is Mode.TELEOP:
                    # on the master's own clock (a driver stamps samples with host time)
                    lat = self.dev.master.now() - self._pending_master_t
                    self.summary.master_to_command_latency_max_s = running_max(
                        self.summary.master_to_command_latency_max_s, lat
                    )
                    self._pending_master_t = None
            except BackendError:
                raise  # a drive fault: the run stops (see run)
            except I2SnakeError as exc:
                self.summary.limit_violations += 1
                self._event("limit", f"snake motors refused: {exc}")
            self._send_instruments()
        if self.observer is not None:  # every tick: a contact can come and go within 10 ms
            self._measure_contact()
        n = self._master_every
        if k % n == (k // n) % n:  # the tip error at 100 Hz, each period one tick later
            self._measure_tip_error(mode)
        if k % n == 0:  # evaluation at the master rate (100 Hz)
            self._evaluate(t, mode)

    def _goal_within_lead(self, goal: np.ndarray) -> np.ndarray:
        """The mapped goal, at most :data:`TIP_LEAD_TIME` of tip motion ahead of the commanded
        tip: a hand faster than ``safety.tip_speed_max`` slips (the mapping re-anchors there)
        instead of queueing motion.  Queued, a 0.3 m hand move in 0.25 s went on moving the tip 60 mm
        for 1.6 s after the hand had stopped (214 mm over 7 s at scale 0.5)."""
        T = self.T_tip_des
        if T is None or self.master_T is None:
            return goal
        lead_p = TIP_LEAD_TIME * self.settings.safety.tip_speed_max
        lead_r = TIP_LEAD_TIME * TIP_TURN_MAX
        d = goal[:3, 3] - T[:3, 3]
        dp = float(np.linalg.norm(d))
        w = pin.log3(goal[:3, :3] @ T[:3, :3].T)
        dr = float(np.linalg.norm(w))
        if dp <= lead_p and dr <= lead_r:
            return goal
        out = goal.copy()
        if dp > lead_p:
            out[:3, 3] = T[:3, 3] + d * (lead_p / dp)
        if dr > lead_r:
            out[:3, :3] = pin.exp3(w * (lead_r / dr)) @ T[:3, :3]
        self.mapping.reanchor(self.master_T, out)
        if not self._slip_said:
            self._slip_said = True
            self._event(
                "limit",
                f"the hand leads the tip by {dp * 1e3:.1f} mm, {dr:.2f} rad (faster than "
                f"safety.tip_speed_max {self.settings.safety.tip_speed_max:g} m/s): the "
                "master slips instead of queueing the motion",
            )
        return out

    def _settle_where_stuck(self, T_tip: np.ndarray) -> None:
        """With the commanded tip still, an IK tip that stays more than
        :data:`SETTLE_TOLERANCE` from it for :data:`SETTLE_TIME` is stuck: the command gives
        way to the reached tip ``T_tip`` and the master slips there (the mapping re-anchored,
        the camera frame kept).  One Gauss–Newton iteration a tick closes a reachable
        command's residual within a few ticks; what stays is a target the snake reaches only
        by a large reconfiguration (joints on their limits, a saddle of its reach), which the
        damped IK creeps out of and then swings through with nobody at the master: a hand
        that had pitched the tip to the sections' limits and stopped saw the yaw joints swing
        0.41 rad (peak 1.5 rad/s) 1.2–1.5 s later, for the last 0.67 mm."""
        T_cmd = self.T_tip_des
        if not np.isfinite(T_tip).all():
            return  # (the hold check has refused such a state)
        tol_p, tol_r = SETTLE_TOLERANCE
        ep, er = distance3(T_tip[:3, 3], T_cmd[:3, 3]), _angle(T_tip, T_cmd)
        if ep <= tol_p and er <= tol_r:
            self._stuck = None
            return
        now = self.clock.now()
        stuck = self._stuck
        if (
            stuck is None
            or distance3(stuck[1][:3, 3], T_cmd[:3, 3]) > tol_p
            or _angle(stuck[1], T_cmd) > tol_r
        ):
            self._stuck = (now, T_cmd.copy())  # (the command moves: a lag, not stuck)
            return
        if now - stuck[0] < SETTLE_TIME:
            return
        self._stuck = None
        self.T_tip_des = T_tip.copy()
        self._goal = T_tip.copy()
        self.mapping.reanchor(self.master_T, T_tip)
        if not self._settle_said:
            self._settle_said = True
            self._event(
                "limit",
                f"the tip settles {ep * 1e3:.2f} mm, {er * 1e3:.1f} mrad short of its command: "
                "the snake gets no closer without a large reconfiguration (joints on their "
                "limits); the master slips there",
            )

    def _adopt_the_snake_lead(self) -> None:
        """The motors were last sent the sections' set-point for the end of the cycle, ahead
        of the command (the snake lead): when that motion stops (a mode change, a hold) the
        command becomes that set-point, where the motors are going.  Sent the command instead,
        the motors turned back (through the tendons' backlash, on the robot): teleoperation
        handed to collision prevention at 40 mm/s ran the tip on 0.40 mm and pulled it back
        0.49 mm, a motor reversal of 2.7 mrad.  Now the motors stop where they were sent and
        the tip comes to rest 0.25 mm on (the sections' servo lag, 0.49 mm at its furthest)."""
        if self._snake_led is not None:
            self.q_snake_cmd = self._snake_led
            self._snake_led = None

    def _measured_arm(self) -> np.ndarray | None:
        """The arm's measured joints, or None when there is no fresh, finite measurement (a
        stale arm is the loop's own fault path; the command then stays)."""
        try:
            q = np.asarray(self.dev.arm.read().position, dtype=float)
        except BackendError:
            return None
        if q.shape != self.q_arm_cmd.shape or not np.isfinite(q).all():
            return None
        return q

    def _follow_the_held_arm(self, q: np.ndarray) -> None:
        """While the arm refuses commands its controller holds it, possibly elsewhere than the
        last command (a session dropped and the arm braked, a jog on the pendant, a blocked
        arm): the command follows the measured joints ``q``, so that the first command it
        accepts again is where it stands.  Kept on the old command, the arm was driven back to
        it at full joint speed when commanding resumed (0.1 rad in 70 ms, nobody at the
        handle)."""
        if np.abs(q - self.q_arm_cmd).max() > ARM_FOLLOW_TOLERANCE:  # (not a servo's settling)
            self.q_arm_cmd = np.clip(q, self.arm.lower, self.arm.upper)
            # the next command starts where the arm stands, not at the last one sent (whose
            # speed check would refuse the step back to the measured joints for ever)
            self.dev.arm.reset_command_history()

    def _check_tracking(self, q: np.ndarray, limit: float) -> bool:
        """A measured arm joint (``q``) more than ``limit`` from its command (the arm blocked,
        or its controller not following while its session says it commands): the platform
        holds where the arm stands until the pedal is pressed again.  Without it, a blocked
        arm's command ran 0.13 rad ahead in 0.5 s and the arm jumped there when freed, nobody
        at the handle.  Returns whether it holds."""
        err = np.abs(q - self.q_arm_cmd)
        i = int(np.argmax(err))
        if err[i] <= limit:
            return False
        self._arm_tracking_hold = True
        self._predict_snake = None
        self.mapping.release()
        self._event(
            "hold",
            f"{self.arm.joint_names[i]} is {err[i]:.3f} rad from its command (beyond "
            f"safety.arm_tracking_max {limit:g} rad): the arm is blocked or not following; "
            "holding where it stands until the pedal is pressed again",
        )
        return True

    def _reset_admittance(self, q_arm: np.ndarray) -> None:
        """The admittance at rest at the handle pose of ``q_arm``: after any hold in global
        positioning, so that no velocity integrated before it moves the arm after it."""
        self.admittance.reset(self.T_world_base @ self.arm.frame_pose(q_arm, "handle"))

    def _check_master_step(self, T_tracker_master: np.ndarray, t: float) -> None:
        """Clutch out on a master step faster than ``safety.master_speed_max`` or turning
        faster than ``safety.master_angular_speed_max`` (an EM tracker's glitch or a sensor
        swap, not a hand): the mapping re-engages at the new pose, so the target never follows
        the jump.  (With the position alone checked, a 90° orientation step in 1 ms with the
        hand still had turned the snake 1.571 rad.)"""
        if self.master_T is None or self.master_t is None or not self.mapping.engaged:
            return
        s = self.settings.safety
        d = float(np.linalg.norm(T_tracker_master[:3, 3] - self.master_T[:3, 3]))
        dt = max(t - self.master_t, self._master_every * self.dt)
        v_max = s.master_speed_max
        if d > v_max * dt:
            self._hold_repeating(
                "master jumped",
                f"master jumped {d * 1e3:.0f} mm in {dt * 1e3:.0f} ms (over {v_max:g} m/s): "
                "clutched out",
            )
            self.mapping.release()
            return
        angle = _angle(T_tracker_master, self.master_T)
        w_max = s.master_angular_speed_max
        if angle > w_max * dt:
            self._hold_repeating(
                "master turned",
                f"master turned {math.degrees(angle):.0f}° in {dt * 1e3:.0f} ms (over "
                f"{w_max:g} rad/s): clutched out",
            )
            self.mapping.release()

    def _ik_hold_reason(self, st: Any) -> str | None:
        """Why the dual-step IK's new state must not be taken, or None: the shaft off the RCM,
        or the tip away from its command (a target out of reach: the IK would go on moving the
        redundant joints towards it while the hand stands still)."""
        s = self.settings.safety
        rcm = self.ik.rcm_error(st)
        if not rcm <= s.rcm_error_max:  # (NaN: not taken either)
            return (
                f"RCM error: the shaft is {rcm * 1e3:.2f} mm off the RCM (limit "
                f"{s.rcm_error_max * 1e3:.2f} mm)"
            )
        T_des = self.T_tip_des
        self._ik_tip = T_tip = self.ik.tip_pose(st)  # (for _settle_where_stuck)
        e = distance3(T_tip[:3, 3], T_des[:3, 3]) if T_des is not None else 0.0
        if not e <= s.tip_error_max:
            return (
                f"target out of reach: the tip is {e * 1e3:.1f} mm from its command "
                f"(limit {s.tip_error_max * 1e3:.1f} mm)"
            )
        return None

    def _instrument_hold_reason(
        self, name: str, q_new: np.ndarray, T_exit_des: np.ndarray
    ) -> str | None:
        """Why the instrument IK's new joints must not be taken, or None: as for the snake
        (:meth:`_ik_hold_reason`), its tip more than ``safety.tip_error_max`` from its
        command — a target out of reach, which the IK would go on chasing with the joints
        while the hand stands still (before: 37 mm from the command, 0.11 rad of creep)."""
        limit = self.settings.safety.tip_error_max
        p_tip = self.instrument_models[name].tip_pose(q_new)[:3, 3]
        e = distance3(p_tip, T_exit_des[:3, 3])
        if not e <= limit:  # (NaN joints: not taken either)
            return (
                f"target out of reach: the {name} tip is {e * 1e3:.1f} mm from its command "
                f"(limit {limit * 1e3:.1f} mm)"
            )
        return None

    def _send_instruments(self) -> None:
        """Every snake period: each instrument's hinges and grasper, within the device's range
        and at most its speed from the set-point it last accepted (as the snake motors are).
        A refused command leaves the runtime's command at that set-point (a hold, the master
        clutched if it drives the instrument), so the command never runs away from the
        instrument.  Before, a quick grip (0 → 0.8 rad in 0.1 s, 8 rad/s against 3 rad/s) was
        refused with the hinges every 10 ms for as long as it was held, and the commanded hinges
        ran 0.785 rad from the instrument, so that even after the grip opened they stayed
        refused."""
        for name, dev in zip(self.instrument_names, self.dev.instruments, strict=True):
            q_i = self.q_instr_cmd[name]
            last = self._instr_sent[name]
            whole = len(q_i) + 1 == dev.dof  # (the device refuses the wrong number of axes)
            cmd = np.empty(dev.dof) if whole else np.append(q_i, self.grasp_cmd[name])
            if whole and last is None:
                append_clipped(q_i, self.grasp_cmd[name], dev.lower, dev.upper, cmd)
            elif whole:
                want = np.append(q_i, self.grasp_cmd[name])
                clip_rate_range(
                    want, last, dev.velocity_limit, dev.command_period, dev.lower, dev.upper, cmd
                )
            try:
                dev.command(cmd)
            except BackendError:
                raise  # a drive fault: the run stops (see run)
            except I2SnakeError as exc:
                self.summary.limit_violations += 1
                if whole and last is not None:  # the command stays where the device is held
                    self.q_instr_cmd[name] = last[:-1].copy()
                    self.grasp_cmd[name] = float(last[-1])
                if self.target == name:  # the master re-engages from there
                    self.mapping.release()
                    self._goal = None
                if name not in self._instr_refused:
                    self._instr_refused.add(name)
                    self._event(
                        "hold", f"{name} refused: {exc}; it holds its last accepted set-point"
                    )
                continue
            if whole:  # the command is what the device took
                self._instr_sent[name] = cmd
                self.q_instr_cmd[name] = cmd[:-1].copy()
                self.grasp_cmd[name] = float(cmd[-1])
            if name in self._instr_refused:
                self._instr_refused.discard(name)
                self._event("instrument", f"{name} accepts commands again")

    def _read_ft(self, mode: Mode, t: float) -> WrenchBlock | None:
        """The F/T samples since the last tick (None if stale: the hands-on modes hold), and
        the stream's counts; kept for /wrench_samples (at loop time ``t`` of the read) when
        they are recorded."""
        try:
            block = self.dev.force_sensor.read_block(self._ft_max)
        except StaleData as exc:  # no fresh handle force: the hands-on modes hold
            if not self._ft_stale:
                self._event("hold", f"stale F/T: {exc}")
                if mode is Mode.GLOBAL:  # at rest: no velocity carried over the gap
                    self._reset_admittance(self.q_arm_cmd)
            self._ft_stale = True
            self._ft_held = self._ft_last = None  # nothing from before the gap is held on
            return None
        if self._ft_stale:
            self._ft_stale = False
            self._event("force", "F/T data fresh again")
        n = len(block)
        sm = self.summary
        sm.ft_samples += n
        sm.ft_samples_dropped += block.dropped
        sm.ft_samples_lost += block.lost
        c = self._ft_since_record
        c[0] += n
        c[1] += block.dropped
        c[2] += block.lost
        self._ft_held = self._ft_last  # the newest before this block
        if n:
            self._ft_last = (float(block.t[-1]), block.wrench[-1].copy(), block.saturated[-1])
            if self.recorder is not None and self.settings.record_ft_samples:
                # the device's times on the loop's clock, by the two clocks' offset at the first
                # read (one offset: per-read offsets would jitter the order of the samples)
                if self._ft_clock_offset is None:
                    self._ft_clock_offset = t - block.t_read
                loop_t = block.t + self._ft_clock_offset
                self._ft_samples.append((loop_t, block.wrench.copy(), block.saturated.copy()))
        return block

    def _write_ft_samples(self, t: float) -> None:
        """One /wrench_samples message of every sample read since the last (if any): times
        on the loop's clock [s], to 0.1 µs (never decreasing; a device's stream clock may put
        two samples 1 ulp apart, which then share a time); force [N] and torque [N·m] to 1e-6,
        the Net F/T's own resolution at its default 1,000,000 counts per unit."""
        if not self._ft_samples or self.recorder is None:
            return
        ts = np.concatenate([b[0] for b in self._ft_samples])
        w = np.concatenate([b[1] for b in self._ft_samples])
        sat = np.concatenate([b[2] for b in self._ft_samples])
        self._ft_samples = []
        self.recorder.write(
            "/wrench_samples",
            t,
            {
                "t": np.round(ts, 7),
                "force_n": np.round(w[:, :3], 6),
                "torque_nm": np.round(w[:, 3:], 6),
                "saturated": sat,
            },
        )

    def _drain_ft(self) -> None:
        """Take what the F/T sensor queued before the loop (a driver streams from when it is
        opened): not counted, its newest held into the first tick."""
        try:
            block = self.dev.force_sensor.read_block(self._ft_max)
        except BackendError:
            return  # (the first tick says what is wrong)
        if len(block):
            self._ft_last = (float(block.t[-1]), block.wrench[-1].copy(), block.saturated[-1])

    def _stack_ft(self, block: WrenchBlock) -> int:
        """Rows ``[held, block…]`` of ``_ft_t``/``_ft_w`` (F/T frame): the newest sample of the
        previous ticks first (held until the block's first sample), then the block; returns
        their number (0 if there has never been a sample)."""
        n = len(block)
        m = 0
        if self._ft_held is not None:
            self._ft_t[0], self._ft_w[0], _ = self._ft_held
            m = 1
        if n:
            self._ft_t[m : m + n] = block.t
            self._ft_w[m : m + n] = block.wrench
            m += n
        return m

    def _check_saturation(self, block: WrenchBlock, m: int, mode: Mode) -> None:
        """Flag samples the sensor cannot resolve: the driver's (or simulator's) flag, or a
        component at or beyond the sensing range, in any of the tick's new samples (with none
        new, the held one).  Entering and leaving is an event; entering stops the hands-on
        mode where it is (the admittance restarts at rest from there)."""
        s = self.settings.safety
        if self._ft_range[0] is not s:  # the ranges as arrays, once per safety settings
            self._ft_range = (
                s,
                np.array(s.ft_force_range, dtype=float),
                np.array(s.ft_torque_range, dtype=float),
            )
        n = len(block)
        if n:
            over = first_beyond_range(
                self._ft_w, m - n, m, block.saturated, self._ft_range[1], self._ft_range[2]
            )
            sat = over >= 0
            worst = self._ft_w[over]
        elif m:  # nothing new: the held sample stands
            sat = self._ft_saturated
            worst = self._ft_w[0]
        else:
            return
        if sat and not self._ft_saturated:
            self._event(
                "hold",
                f"F/T saturated (|F| {float(np.linalg.norm(worst[:3])):.1f} N, "
                f"|τ| {float(np.linalg.norm(worst[3:])):.2f} N·m): {mode.value} mode holds",
            )
            if mode is Mode.GLOBAL:  # at rest where the handle is commanded now
                self._reset_admittance(self.q_arm_cmd)
        elif not sat and self._ft_saturated:
            self._event("force", "F/T back within its range")
        self._ft_saturated = sat

    def _snake_predictor(self, st: Any, goal: np.ndarray) -> Callable[[float], np.ndarray]:
        """The snake's sections ``horizon`` seconds ahead: the commanded tip keeps moving
        towards the held master goal at the speed limit (as the next ticks will move it), and
        one IK iteration from this tick's solution follows it."""
        T_now, s = self.T_tip_des, self.settings.safety

        def predict(horizon: float) -> np.ndarray:
            T_ahead = _se3_step_limit(T_now, goal, s.tip_speed_max * horizon, 2.0 * horizon)
            return self.ik.snake_step(st, T_ahead)  # step (i): the arm's step is not needed

        return predict

    def _limit(self, q_new, q_old, lo, hi, vmax, dt) -> np.ndarray:
        """``q_new`` within [lo, hi] (a clip counts as a limit violation) and at most
        ``vmax·dt`` from ``q_old``."""
        out = np.empty(len(q_old))
        if limit_step(np.asarray(q_new, dtype=float), q_old, lo, hi, vmax, dt, out):
            self.summary.limit_violations += 1
        return out

    # -- evaluation -----------------------------------------------------------------------------
    def _nullspace_drift(self, T_tip: np.ndarray, T_base: np.ndarray) -> None:
        """The tip (``T_tip``, observed) this far from where collision prevention started, and
        the shaft (``T_base``, the observed snake base) this far from the point where it
        crossed the RCM then: the RCM error of collision prevention, which holds the snake
        still in the mouth.  It was measured in teleoperation only, so a run without it read
        0 and passed ``rcm_error_max`` unmeasured (the shipped nullspace_elbow: 0.0 against
        1 mm; measured, 0.6 nm).  The pivot, not the RCM itself: a global positioning before
        may have left the shaft off it (up to ``safety.rcm_shift_max``, which teleoperation
        then moves the RCM onto), and that is not collision prevention's error."""
        sm = self.summary
        d = distance3(T_tip[:3, 3], self._tip_ref)
        sm.ee_drift_nullspace_max_m = running_max(sm.ee_drift_nullspace_max_m, d)
        sm.rcm_error_max_m = running_max(sm.rcm_error_max_m, rcm_distance(T_base, self._rcm_ref))

    def _nullspace_drift_now(self) -> None:
        """:meth:`_nullspace_drift` from the tip and base observed now (at a release, at the
        run's end); a reading that fails is the loop's own checks' business, not a measure."""
        try:
            self._nullspace_drift(self._observed_tip(), self._observed_base())
        except BackendError:
            pass

    def _measure_contact(self) -> None:
        """The observed contacts after the last physics step, every tick: into the run's
        largest force, a warning above ``safety.contact_force_max``, and the tick's evaluation
        (:meth:`_evaluate` records them at 100 Hz).  Read at the evaluations only, a contact's
        peak between two of them was lost: the tip swept 3 cm sideways into the oral cavity's
        wall read 1.27 N and passed a 2 N criterion, its peak 2.12 N."""
        sm = self.summary
        f, contacts = self._contact_now = self.observer.contact_force()
        sm.contact_force_max_n = running_max(sm.contact_force_max_n, f)
        limit = self.settings.safety.contact_force_max
        if f > limit and not self._contact_warned:  # once per contact episode
            self._contact_warned = True
            worst = max(contacts, key=lambda c: c.force).link if contacts else "?"
            self._event(
                "contact",
                f"contact force {f:.1f} N on {worst}, above safety.contact_force_max {limit:g} N",
            )
        elif f < CONTACT_REARM * limit:
            self._contact_warned = False

    def _measure_tip_error(self, mode: Mode) -> None:
        """The tip tracking error (the observed tip, and the tip of the measured joints and
        motors, against the commanded tip), once per master period, at a tick that moves one
        later each period: every phase of the snake's 100 Hz cycle is measured within 10
        periods.  On the tick of the snake's set-point the motors stand where the command is
        (they were sent the end of the cycle ahead: ``teleop.snake_lead``), and only then; a
        tick later they already stand at the next cycle's end.  Measured on that tick alone,
        the retroflexed look back at the tip's speed limit read 0.05 mm from the measured
        motors, where every other phase reads up to 0.43 mm — and on the robot, without an
        observer, that is the tip criterion's measure.  It is taken once the mapping has
        followed the master (a sample after the one it engaged on): a master clutched out at
        every sample — millimetres typed for metres, each 10 ms step a "jump" — re-engaged at
        each and measured the still tip's offset from its still command, which passed."""
        if not (
            mode is Mode.TELEOP
            and self.T_tip_des is not None
            and self.mapping.engaged
            and self._followed
        ):
            return
        sm = self.summary
        p_des = self.T_tip_des[:3, 3]
        if self.target == "snake":
            p_target = self._observed_tip()[:3, 3]
        else:
            p_target = self._observed_link(f"{self.target}_tip")[:3, 3]
        e = distance3(p_target, p_des)
        sm.tip_tracking_error_max_m = running_max(sm.tip_tracking_error_max_m, e)
        if self.target == "snake":
            p_fk = self._measured_tip_fk()[:3, 3] if self.observer is not None else p_target
            sm.tip_tracking_error_fk_max_m = running_max(
                sm.tip_tracking_error_fk_max_m, distance3(p_fk, p_des)
            )
            self._fk_n += 1
        self._err_sum += e
        self._err_n += 1

    def _evaluate(self, t: float, mode: Mode) -> None:
        sm = self.summary
        T_tip = self._observed_tip()
        T_base = self._observed_base()
        rcm = rcm_distance(T_base, self.T_world_rcm[:3, 3])
        if mode is Mode.TELEOP:
            sm.rcm_error_max_m = running_max(sm.rcm_error_max_m, rcm)
        if mode is Mode.NULLSPACE and self._tip_ref is not None:
            self._nullspace_drift(T_tip, T_base)
        z_base = self.T_world_rcm[:3, 2]
        bend = math.acos(float(np.clip(T_tip[:3, 2] @ z_base, -1.0, 1.0)))  # (NaN stays NaN)
        sm.tip_bend_max_rad = running_max(sm.tip_bend_max_rad, bend)
        # the commanded elbow and snake base (arm base frame), from one forward kinematics
        T_elbow, T_sb = self.arm.frame_poses(self.q_arm_cmd, ("lbr_iiwa_link_5", "snake_base"))
        Tw = self.T_world_base
        sm.elbow_travel_m = running_max(
            sm.elbow_travel_m, world_distance(Tw, T_elbow[:3, 3], self._elbow0)
        )
        sm.arm_travel_m = running_max(sm.arm_travel_m, world_distance(Tw, T_sb[:3, 3], self._base0))
        p_tip = T_tip[:3, 3]
        for name, p in self.targets.items():
            d = distance3(p_tip, p)
            sm.target_distance_min_m[name] = running_min(
                sm.target_distance_min_m.get(name, math.inf), d
            )
        if self.observer is not None:
            f, contacts = self._contact_now
            if self.recorder is not None:
                self.recorder.write(
                    "/contacts",
                    t,
                    {
                        "force_max_n": f,
                        "contacts": [
                            {"link": c.link, "force_n": c.force, "position_m": c.position_in_world}
                            for c in contacts[:8]
                        ],
                    },
                )
        if (
            self.recorder is not None
            and self.dev.camera is not None
            and self._ticks % self._camera_every == 1
        ):
            from i2snake.recording.mcap_log import jpeg_message

            frame = self.dev.camera.read()
            self.recorder.write(
                "/camera",
                t,
                jpeg_message(frame.t, frame.rgb),
                schema_name="foxglove.CompressedImage",
            )
        if self.recorder is not None:
            rec = self.recorder
            rec.write("/mode", t, {"mode": mode.value})
            rec.write(
                "/tip",
                t,
                {
                    "actual_m": T_tip[:3, 3],
                    "desired_m": None if self.T_tip_des is None else self.T_tip_des[:3, 3],
                    "rcm_error_m": rcm,
                },
            )
            rec.write(
                "/command",
                t,
                {
                    "arm_rad": self.q_arm_cmd,
                    "snake_rad": self.q_snake_cmd,
                    "motors_rad": self.phi_cmd,
                    "instruments_rad": {
                        n: np.append(self.q_instr_cmd[n], self.grasp_cmd[n])
                        for n in self.instrument_names
                    },
                },
            )
            arm_m, snake_m = self.dev.arm.read(), self.dev.snake.read()
            measured = {
                "arm_rad": arm_m.position,
                "arm_torque_nm": arm_m.effort,
                "motors_rad": snake_m.position,
                "motor_current_a": snake_m.effort,
            }
            if arm_m.external_torque is not None:  # the controller's estimate (FRI, sim)
                measured["arm_external_torque_nm"] = arm_m.external_torque
            rec.write("/measured", t, measured)
            if self.observer is not None and hasattr(self.observer, "joint_positions"):
                # the simulator's true joints (not what a controller may read): for drawing
                # the run as it was
                rec.write("/ground_truth", t, self.observer.joint_positions())
            if self.target != "snake":
                rec.write(
                    "/instrument_tip",
                    t,
                    {
                        "name": self.target,
                        "actual_m": self._observed_link(f"{self.target}_tip")[:3, 3],
                    },
                )

    # -- the loop ----------------------------------------------------------------------------
    def run(
        self,
        duration: float,
        progress: Callable[[float], None] | None = None,
        stop: Sequence[int] = (),
    ) -> Summary:
        """Run for ``duration`` seconds of clock time; return the summary.

        The run ends when the clock reaches ``duration`` (at most ``duration / dt`` ticks):
        on a clock of ticks (the simulator's, the emulated scripts') that is the ticks; on a
        wall clock (the robot) it is wall time, however many ticks ran late.  Counted in
        ticks, a loop that ran late ran on past it: ``teleop --backend real --duration 3.5``
        lasted 4.2 s in a loaded interpreter.

        ``stop``: checked every tick; once it holds a signal number (``stop_requests`` of
        :mod:`i2snake.sim.gui`: Ctrl-C, SIGTERM) the run holds and ends, with the stop as the
        summary's ``fault`` (a stopped run is not a pass)."""
        import signal
        import time

        n = round(duration / self.dt)
        end = (n - 0.5) * self.dt  # (half a tick short: the clock's rounding is not a tick)
        wall0 = time.perf_counter()
        with GcPauses() as pauses:
            for i in range(n):
                if stop:
                    name = signal.Signals(stop[0]).name
                    of = "" if duration >= UNTIL_STOPPED else f" of {duration:g} s"
                    self.summary.fault = f"stopped by {name} after {self.clock.now():.2f} s{of}"
                    self._event("fault", f"{self.summary.fault}; holding")
                    break
                try:
                    self.tick()
                except BackendError as exc:
                    # a device failed (drive fault, lost heartbeat, stale feedback): hold — no
                    # further command — and end the run; the caller closes the devices (safe stop)
                    self.summary.fault = str(exc)
                    self._event("fault", f"{exc}; holding and stopping the run")
                    break
                self.clock.wait_next()
                if progress is not None and i % 100 == 0:
                    progress(self.clock.now())
                if self.clock.now() >= end:
                    break
        return self.finish(time.perf_counter() - wall0, pauses)

    def finish(self, wall_seconds: float, pauses: GcPauses | None = None) -> Summary:
        """Close the books: the summary of everything run so far."""
        sm = self.summary
        if self.settings.record_ft_samples:
            self._write_ft_samples(self.clock.now())  # the last, partial period's samples
        if not sm.fault and self.modes.mode is Mode.NULLSPACE and self._tip_ref is not None:
            # a press still held at the end is measured there, as a release is: pressed 3 ms
            # before the end, after the last evaluation, its drift (and RCM error) read 0 and
            # passed a 10 µm criterion; 0.20 mm with the tip coasting from teleoperation.
            # (After a fault the devices may not read: that run fails anyway.)
            self._nullspace_drift_now()
        if pauses is not None:
            sm.gc_collections, sm.gc_pause_max_s = pauses.collections, pauses.max_pause
        sm.duration_s = self.clock.now()
        sm.wall_seconds = wall_seconds
        sm.tip_tracking_error_mean_m = self._err_sum / self._err_n if self._err_n else 0.0
        sm.tip_tracking_samples = self._err_n
        sm.tip_tracking_fk_samples = self._fk_n
        sm.deadline_misses = self.clock.deadline_misses
        sm.mode_seconds = {m.value: self.modes.seconds[m] for m in Mode}
        sm.holds = sum(1 for e in self.events if e.kind == "hold") + self._repeats_unsaid
        sm.events = [{"t": e.t, "kind": e.kind, "text": e.text} for e in self.events]
        return sm
