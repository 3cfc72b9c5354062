"""Device roles as small base classes: the controller sees only these, never sim or real.

The shape follows python-can's ``BusABC``: each public method holds the shared checks once
(open/closed, shape, NaN, limits, stale data) and calls a small private hook (``_command``,
``_read`` …) that a backend overrides.  So a simulated and a real device cannot differ in how
they treat a bad command.  ``close()`` is idempotent and, for anything that moves, is a safe
stop; backends are context managers.

Roles (units SI, frames named):

===================  =========================================================================
``JointActuators``   joint-space position command, measured position/velocity/effort — the
                     7 snake motors (capstan angles [rad], currents [A]), the instrument motors
                     (2 × (5 + grasper)), and, through ``Arm``, the iiwa ([rad], [N·m]).
``Arm``              the iiwa: 1 kHz joint position command plus the FRI-like session state.
``ForceSensor``      the wrench at the handle, in the sensor frame [N], [N·m]: the newest sample
                     (``read``) or every sample since the previous block read
                     (``read_block``, the 8 kHz stream the admittance integrates).
``Master``           the hand-held master's 6-DOF pose in the tracker frame [m] and grip [rad].
``Pedals``           the three foot pedals (held or not).
``Camera``           RGB frames from the tip camera.
===================  =========================================================================

Time: every measurement carries ``t`` [s] on the backend's own clock (``now()``: simulated
time in sim, ``time.monotonic()`` on hardware).  A measurement older than ``max_age`` is stale:
``read()`` raises :class:`StaleData`, and the controller holds still.
"""

from __future__ import annotations

import abc
import enum
import logging
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from i2snake.backends._checks import check_block, check_joint_command, check_pose, debias_wrench
from i2snake.errors import I2SnakeError, InvalidInput, NotWithinLimits

log = logging.getLogger(__name__)


class BackendError(I2SnakeError):
    """A device failed or refused a request."""


class BackendClosed(BackendError):
    """The backend was used after ``close()``."""


class StaleData(BackendError):
    """The newest measurement is older than the backend's ``max_age``."""

    def __init__(self, device: str, age: float, max_age: float) -> None:
        self.device, self.age, self.max_age = device, age, max_age
        what = "no data yet" if age == math.inf else f"newest data is {age * 1e3:.1f} ms old"
        super().__init__(f"{device}: {what} (limit {max_age * 1e3:.1f} ms)")


class DeviceFault(BackendError):
    """The device reported a fault (EMCY, lost heartbeat, bad connection quality…)."""


# ---------------------------------------------------------------------------------------------
# measurements


@dataclass(frozen=True)
class JointState:
    """Measured joint state.

    Attributes:
        t: Time of the measurement on the backend clock [s].
        position: Joint or motor positions [rad] (or [m] for prismatic joints).
        velocity: Velocities [rad/s]; NaN where the device does not measure it.
        effort: Motor current [A] for tendon motors, joint torque [N·m] for the arm.
    """

    t: float
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class ArmSession(enum.Enum):
    """Session states of the arm link (FRI's names)."""

    IDLE = "IDLE"
    MONITORING_WAIT = "MONITORING_WAIT"
    MONITORING_READY = "MONITORING_READY"
    COMMANDING_WAIT = "COMMANDING_WAIT"
    COMMANDING_ACTIVE = "COMMANDING_ACTIVE"


class LinkQuality(enum.IntEnum):
    """Connection quality of the arm link (FRI's scale)."""

    POOR = 0
    FAIR = 1
    GOOD = 2
    EXCELLENT = 3


@dataclass(frozen=True)
class ArmState(JointState):
    """Measured arm state plus the link's session state and quality, and the controller's
    estimate of the external torque at each joint [N·m] (FRI's ``externalTorque``: measured
    less the model's; ``None`` where the backend has none)."""

    session: ArmSession = ArmSession.IDLE
    quality: LinkQuality = LinkQuality.POOR
    external_torque: np.ndarray | None = None


@dataclass(frozen=True)
class Wrench:
    """Force [N] and torque [N·m] applied at the handle, in the F/T sensor frame."""

    t: float
    force: np.ndarray
    torque: np.ndarray
    saturated: bool = False

    @property
    def vector(self) -> np.ndarray:
        """``(fx, fy, fz, tx, ty, tz)``."""
        return np.concatenate([self.force, self.torque])


@dataclass(frozen=True)
class WrenchBlock:
    """The F/T samples of one block read, oldest first (:meth:`ForceSensor.read_block`).

    Attributes:
        t: Sample times on the backend clock [s], shape (n,), strictly increasing.
        wrench: ``(fx, fy, fz, tx, ty, tz)`` per sample [N, N·m], shape (n, 6), sensor frame,
            bias removed (a backend's ``_read_block`` hook returns it before the bias).
        saturated: Per sample, shape (n,): the sensor or driver flagged it.
        t_read: When the block was read, on the backend clock [s].
        dropped: Samples received since the previous block read but not in this block: the
            oldest, beyond the bound (``max_samples``) or the driver's queue.
        lost: Samples the transport lost since the previous block read (gaps in a sequence
            counter); 0 where the backend cannot tell.
        complete: True if the block holds every sample the backend took since the previous
            block read (a streaming backend).  False from a backend that knows only its
            newest sample (the default hook): what came between is unknown, and the runtime
            holds that sample over the whole tick, as it did before blocks.
    """

    t: np.ndarray
    wrench: np.ndarray
    saturated: np.ndarray
    t_read: float = math.nan
    dropped: int = 0
    lost: int = 0
    complete: bool = True

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def sample(self, i: int) -> Wrench:
        """Sample ``i`` (negative counts from the newest) as a :class:`Wrench`."""
        w = self.wrench[i]
        return Wrench(float(self.t[i]), w[:3], w[3:], bool(self.saturated[i]))

    @property
    def newest(self) -> Wrench | None:
        """The newest sample, or None for an empty block."""
        return self.sample(-1) if len(self) else None


@dataclass(frozen=True)
class MasterSample:
    """Pose of the hand-held master in the tracker frame and its grip angle.

    Attributes:
        t: Time [s].
        T_tracker_master: 4×4 pose, translation in [m].
        grip: Opening of the gripper [rad] (0 = closed).
        buttons: Device buttons that are held (names are device-specific).
    """

    t: float
    T_tracker_master: np.ndarray
    grip: float = 0.0
    buttons: frozenset[str] = frozenset()


class Pedal(enum.Enum):
    """The three foot pedals, one per mode of the paper."""

    GLOBAL = "global"
    TELEOP = "teleop"
    NULLSPACE = "nullspace"


@dataclass(frozen=True)
class PedalState:
    """Which pedals are held at time ``t`` [s]."""

    t: float
    held: frozenset[Pedal] = frozenset()


@dataclass(frozen=True)
class CameraFrame:
    """One RGB image, ``rgb`` of shape (height, width, 3), dtype uint8."""

    t: float
    rgb: np.ndarray
    depth: np.ndarray | None = None


# ---------------------------------------------------------------------------------------------
# base classes


class Backend(abc.ABC):
    """What every device backend shares: a name, a clock, freshness checks and ``close()``.

    Args:
        name: Device name used in messages.
        max_age: A measurement older than this is stale [s]; ``math.inf`` disables the check.
    """

    role: ClassVar[str] = "device"

    def __init__(self, name: str, *, max_age: float = math.inf) -> None:
        self.name = name
        self.max_age = float(max_age)
        self._closed = False

    # lifecycle ----------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    def close(self) -> None:
        """Release the device; for anything that moves, stop it safely first.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._close()
        except Exception:  # a failing close must not hide the reason we are closing
            log.exception("%s: error while closing", self.name)

    def _close(self) -> None:  # noqa: B027 - optional hook
        """Hook: release resources (and stop motion)."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _ensure_open(self) -> None:
        if self._closed:
            raise BackendClosed(f"{self.name}: used after close()")

    # time ---------------------------------------------------------------------------------
    @abc.abstractmethod
    def now(self) -> float:
        """Current time on this backend's clock [s]."""

    def _check_fresh(self, t: float) -> None:
        if self.max_age == math.inf:  # no age is beyond it: the clock need not be read
            return
        age = self.now() - t
        if age > self.max_age:
            raise StaleData(self.name, age, self.max_age)


class JointActuators(Backend):
    """Position-commanded joints or motors.

    Args:
        name: Device name.
        joint_names: One name per axis, in command order.
        lower, upper: Position limits [rad]; a command outside raises :class:`NotWithinLimits`.
        velocity_limit: Largest allowed commanded speed [rad/s]: consecutive commands may
            differ by at most ``velocity_limit · command_period``.
        command_period: Nominal time between commands [s] (the loop rate's period).
        max_age: Staleness limit of measurements [s].
    """

    role = "actuators"

    def __init__(
        self,
        name: str,
        joint_names: tuple[str, ...],
        lower: np.ndarray,
        upper: np.ndarray,
        velocity_limit: np.ndarray,
        command_period: float,
        *,
        max_age: float = math.inf,
    ) -> None:
        super().__init__(name, max_age=max_age)
        self.joint_names = tuple(joint_names)
        n = len(self.joint_names)
        self.lower = np.asarray(lower, dtype=float).reshape(n)
        self.upper = np.asarray(upper, dtype=float).reshape(n)
        self.velocity_limit = np.asarray(velocity_limit, dtype=float).reshape(n)
        self.command_period = float(command_period)
        self._last_command: np.ndarray | None = None
        self._lower_tol = self.lower - 1e-9
        self._upper_tol = self.upper + 1e-9
        self._step_max = (self.velocity_limit * (1 + 1e-6) + 1e-12) * self.command_period

    @property
    def dof(self) -> int:
        """Number of axes."""
        return len(self.joint_names)

    def check_command(self, position: np.ndarray) -> np.ndarray:
        """Validate a position command (shape, finite, limits, speed) and return it as floats."""
        q = np.asarray(position, dtype=float)
        if q.shape != (self.dof,):
            raise InvalidInput(
                f"{self.name}: expected {self.dof} positions {self.joint_names}, got shape {q.shape}"
            )
        # one compiled pass: finite, within the limits, and — each set-point is reached within
        # one period, whatever time has passed since the previous one — a step per command
        # that the velocity limit bounds
        last = self._last_command
        code, i = check_joint_command(
            q,
            self._lower_tol,
            self._upper_tol,
            q if last is None else last,
            last is not None,
            self._step_max,
        )
        if code == 1:
            raise InvalidInput(f"{self.name}: command must be finite, got {q.tolist()}")
        if code == 2:
            raise NotWithinLimits(
                self.joint_names[i], float(q[i]), float(self.lower[i]), float(self.upper[i])
            )
        if code == 3:
            raise NotWithinLimits(
                f"{self.joint_names[i]} velocity",
                float(abs(q[i] - last[i]) / self.command_period),
                -float(self.velocity_limit[i]),
                float(self.velocity_limit[i]),
            )
        return q

    def command(self, position: np.ndarray) -> None:
        """Send a position set-point [rad] for every axis (checked first)."""
        self._ensure_open()
        self._send_checked(position)

    def _send_checked(self, position: np.ndarray) -> None:
        """The command path after the open check: validate, send, remember."""
        q = self.check_command(position)
        self._command(q)
        self._last_command = q.copy()

    @property
    def last_command(self) -> np.ndarray | None:
        """The last position accepted by :meth:`command` (a copy; None before the first, or
        after :meth:`reset_command_history`)."""
        return None if self._last_command is None else self._last_command.copy()

    def reset_command_history(self) -> None:
        """Forget the previous command (after a hold or re-enable, the next may start anywhere
        the device measures)."""
        self._last_command = None

    def read(self) -> JointState:
        """The newest measured state (raises :class:`StaleData` if too old)."""
        self._ensure_open()
        state = self._read()
        self._check_fresh(state.t)
        return state

    @abc.abstractmethod
    def _command(self, position: np.ndarray) -> None:
        """Hook: send a validated command."""

    @abc.abstractmethod
    def _read(self) -> JointState:
        """Hook: return the newest measurement."""


class Arm(JointActuators):
    """The iiwa: joint position commands at 1 kHz and the link's session state.

    Commands are only passed on while the session is ``COMMANDING_ACTIVE`` and the quality is
    at least ``GOOD``; otherwise :meth:`command` raises :class:`DeviceFault` (the controller
    holds).
    """

    role = "arm"

    def command(self, position: np.ndarray) -> None:
        """Send a joint position command [rad]; refused unless the link can command (session
        ``COMMANDING_ACTIVE``, quality ``GOOD`` or better) on fresh data."""
        self._ensure_open()
        t, session, quality = self._link_state()
        if session is not ArmSession.COMMANDING_ACTIVE or quality < LinkQuality.GOOD:
            raise DeviceFault(
                f"{self.name}: cannot command in session {session.value} with quality {quality.name}"
            )
        self._check_fresh(t)
        self._send_checked(position)  # (open: checked above)

    def _link_state(self) -> tuple[float, ArmSession, LinkQuality]:
        """Hook: (time of the newest data [s], session, quality); by default from ``_read()``;
        a backend may answer it more cheaply."""
        state = self._read()
        if not isinstance(state, ArmState):
            raise BackendError(f"{self.name}: _read() must return an ArmState")
        return state.t, state.session, state.quality

    def read(self) -> ArmState:
        """The newest measured arm state."""
        state = super().read()
        if not isinstance(state, ArmState):
            raise BackendError(f"{self.name}: _read() must return an ArmState")
        return state


class ForceSensor(Backend):
    """A 6-axis force/torque sensor at the handle.

    Two reads: :meth:`read`, the newest sample; :meth:`read_block`, every sample since the
    previous block read (the sensor's own rate: 8 kHz in the paper), oldest first and bounded.
    Both remove the bias, refuse a non-finite sample (:class:`DeviceFault`) and raise
    :class:`StaleData` when the newest sample is older than ``max_age``.
    """

    role = "force_sensor"

    def __init__(
        self, name: str, *, max_age: float = math.inf, bias: np.ndarray | None = None
    ) -> None:
        super().__init__(name, max_age=max_age)
        self.bias = np.zeros(6) if bias is None else np.asarray(bias, dtype=float).reshape(6)
        self._block_newest = -math.inf  # time of the newest sample a block read returned [s]

    def read(self) -> Wrench:
        """The newest wrench, bias removed (raises :class:`StaleData` if too old)."""
        self._ensure_open()
        w = self._read()
        self._check_fresh(w.t)
        f, tau = w.force, w.torque
        if not (
            type(f) is np.ndarray
            and f.shape == (3,)
            and type(tau) is np.ndarray
            and tau.shape == (3,)
        ):  # (the compiled pass takes any 3-arrays as they are)
            f = np.asarray(f, dtype=float).reshape(3)
            tau = np.asarray(tau, dtype=float).reshape(3)
        v = np.empty(6)
        if not debias_wrench(f, tau, self.bias, v):
            raise DeviceFault(f"{self.name}: non-finite wrench {v.tolist()}")
        return Wrench(w.t, v[:3], v[3:], w.saturated)  # views of this reading's own array

    def read_block(self, max_samples: int) -> WrenchBlock:
        """Every sample since the previous block read, oldest first, bias removed.

        Args:
            max_samples: The bound: of more samples, the oldest are dropped (and counted in
                the block's ``dropped``).

        The newest sample — this block's, or the previous block's when nothing new came —
        must be fresh (:class:`StaleData` otherwise); a non-finite sample, or times that do
        not increase, raise :class:`DeviceFault`.  Samples no newer than the previous block's
        newest are not returned again.  :meth:`read` does not consume samples.  The block's
        arrays are the hook's own (a hook returns arrays it does not reuse).
        """
        self._ensure_open()
        if not (isinstance(max_samples, int | np.integer) and max_samples >= 1):
            raise InvalidInput(
                f"{self.name}: max_samples must be an integer >= 1, got {max_samples!r}"
            )
        max_samples = int(max_samples)
        raw = self._read_block(max_samples)
        t_read = self.now()
        t, w, sat = raw.t, raw.wrench, raw.saturated
        if not (
            type(t) is np.ndarray
            and t.dtype == np.float64
            and type(w) is np.ndarray
            and w.dtype == np.float64
            and type(sat) is np.ndarray
            and sat.dtype == np.bool_
        ):
            t = np.asarray(t, dtype=float)
            w = np.asarray(w, dtype=float)
            sat = np.asarray(sat, dtype=bool)
        n = t.shape[0] if t.ndim == 1 else -1
        if n < 0 or w.shape != (n, 6) or sat.shape != (n,):
            raise DeviceFault(
                f"{self.name}: malformed block (times {t.shape}, wrenches {w.shape}, "
                f"flags {sat.shape}; expected (n,), (n, 6), (n,))"
            )
        code, first, start, out = check_block(t, w, self.bias, self._block_newest, max_samples)
        if code < 0:
            raise DeviceFault(f"{self.name}: sample times are not finite and increasing")
        if start < n:
            t, sat, newest = t[start:], sat[start:], float(t[-1])
        else:
            t, sat, newest = t[n:], sat[n:], self._block_newest
        if self.max_age < math.inf and t_read - newest > self.max_age:  # (-inf: nothing yet)
            raise StaleData(self.name, t_read - newest, self.max_age)
        if code > 0:
            bad = code - 1
            raise DeviceFault(
                f"{self.name}: non-finite wrench {out[bad].tolist()} at t = {t[bad]:.6f} s"
            )
        self._block_newest = newest
        dropped = int(raw.dropped) + start - first  # beyond the bound: the oldest go
        return WrenchBlock(t, out, sat, t_read, dropped, int(raw.lost), bool(raw.complete))

    def set_bias(self, bias: np.ndarray) -> None:
        """Set the bias subtracted from every reading [N, N·m]."""
        b = np.asarray(bias, dtype=float)
        if b.shape != (6,) or not np.all(np.isfinite(b)):
            raise InvalidInput(f"{self.name}: bias must be 6 finite numbers, got {bias!r}")
        self.bias = b

    @abc.abstractmethod
    def _read(self) -> Wrench:
        """Hook: the raw wrench (before bias)."""

    def _read_block(self, max_samples: int) -> WrenchBlock:
        """Hook: the raw samples (before bias) since the previous block read, oldest first;
        at most ``max_samples`` of them need be returned (the others count as ``dropped``).

        This default, for a backend that cannot do better, is its newest sample from
        :meth:`_read` (``complete=False``); the public method leaves it out when it is the
        one the previous block already returned."""
        w = self._read()
        v = np.empty((1, 6))
        v[0, :3] = w.force
        v[0, 3:] = w.torque
        return WrenchBlock(np.array([float(w.t)]), v, np.array([bool(w.saturated)]), complete=False)


class Master(Backend):
    """The hand-held master: pose in the tracker frame and grip."""

    role = "master"

    def read(self) -> MasterSample:
        """The newest sample (raises :class:`StaleData` if too old)."""
        self._ensure_open()
        s = self._read()
        self._check_fresh(s.t)
        T = np.asarray(s.T_tracker_master, dtype=float)
        code = check_pose(T, 1e-6) if T.shape == (4, 4) else 1
        if code == 1 or not math.isfinite(s.grip):
            raise DeviceFault(f"{self.name}: malformed master sample")
        if code == 2:
            raise DeviceFault(f"{self.name}: master rotation is not orthonormal")
        return s

    @abc.abstractmethod
    def _read(self) -> MasterSample:
        """Hook: the newest sample."""


class Pedals(Backend):
    """The three foot pedals."""

    role = "pedals"

    def read(self) -> PedalState:
        """Which pedals are held now."""
        self._ensure_open()
        s = self._read()
        self._check_fresh(s.t)
        return s

    @abc.abstractmethod
    def _read(self) -> PedalState:
        """Hook: the pedal state."""


class Camera(Backend):
    """The tip camera."""

    role = "camera"

    def __init__(self, name: str, width: int, height: int, *, max_age: float = math.inf) -> None:
        super().__init__(name, max_age=max_age)
        self.width, self.height = int(width), int(height)

    def read(self) -> CameraFrame:
        """The newest frame (shape checked)."""
        self._ensure_open()
        f = self._read()
        if f.rgb.shape != (self.height, self.width, 3) or f.rgb.dtype != np.uint8:
            raise DeviceFault(
                f"{self.name}: expected a {self.height}×{self.width}×3 uint8 frame, got {f.rgb.shape} {f.rgb.dtype}"
            )
        return f

    @abc.abstractmethod
    def _read(self) -> CameraFrame:
        """Hook: capture or fetch the newest frame."""


@dataclass
class BackendSet:
    """The devices of one platform, as the runtime sees them."""

    snake: JointActuators
    arm: Arm
    force_sensor: ForceSensor
    master: Master
    pedals: Pedals
    instruments: list[JointActuators] = field(default_factory=list)
    camera: Camera | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def all(self) -> list[Backend]:
        """Every backend in the set."""
        out: list[Backend] = [self.snake, self.arm, self.force_sensor, self.master, self.pedals]
        out += self.instruments
        if self.camera is not None:
            out.append(self.camera)
        return out

    def close(self) -> None:
        """Close all: motors first (safe stop), then the sensors."""
        for b in self.all():
            b.close()
