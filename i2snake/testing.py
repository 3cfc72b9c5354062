"""``check_backend()``: the contract every backend — simulated, emulated-real or a third
party's — must pass (in the spirit of Gymnasium's ``check_env``).

Each check states what it found when it fails, so a backend author can fix it from the message.
The checks are the same for sim and real: that is how "the controller cannot tell sim from real"
is enforced.

Usage::

    from i2snake.testing import check_backend
    with make_my_backend() as b:
        check_backend(b, advance=lambda: my_world.step(10))

``advance`` lets time pass (steps a simulator, or sleeps a little for a device on a real
transport); it is called between reads that must show progress.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from i2snake.backends.base import (
    Arm,
    ArmSession,
    ArmState,
    Backend,
    BackendClosed,
    Camera,
    CameraFrame,
    DeviceFault,
    ForceSensor,
    JointActuators,
    JointState,
    Master,
    MasterSample,
    Pedal,
    Pedals,
    PedalState,
    Wrench,
    WrenchBlock,
)
from i2snake.errors import InvalidInput, NotWithinLimits


class ContractViolation(AssertionError):
    """A backend does not honour the backend contract."""


def _require(cond: bool, backend: Backend, what: str) -> None:
    if not cond:
        raise ContractViolation(f"{type(backend).__name__} {backend.name!r}: {what}")


def _check_time(b: Backend, t: float) -> None:
    _require(
        isinstance(t, float) and math.isfinite(t),
        b,
        f"measurement time must be a finite float, got {t!r}",
    )
    _require(t <= b.now() + 1e-9, b, f"measurement time {t} is in the future (now {b.now()})")


def check_backend(
    backend: Backend, advance: Callable[[], None] | None = None, *, close: bool = True
) -> None:
    """Check ``backend`` against the contract of its role; raise :class:`ContractViolation`.

    Args:
        backend: An open backend.
        advance: Lets time pass between reads (see the module docstring).
        close: Also check that ``close()`` is idempotent and that use after close raises.
            The backend is closed afterwards.
    """
    advance = advance or (lambda: None)
    _require(
        isinstance(backend.name, str) and backend.name != "", backend, "needs a non-empty name"
    )
    t0 = backend.now()
    advance()
    _require(backend.now() >= t0, backend, "clock went backwards")

    if isinstance(backend, JointActuators):
        _check_actuators(backend, advance)
    elif isinstance(backend, ForceSensor):
        w = backend.read()
        _require(isinstance(w, Wrench), backend, "read() must return a Wrench")
        _check_time(backend, w.t)
        _require(
            w.force.shape == (3,) and w.torque.shape == (3,),
            backend,
            "force and torque must have 3 values each",
        )
        _require(np.all(np.isfinite(w.vector)), backend, "wrench must be finite")
        _check_blocks(backend, advance)
        bias = w.vector.copy()
        backend.set_bias(bias + backend.bias)
        w2 = backend.read()
        _require(np.all(np.abs(w2.vector) < np.abs(bias) + 1e3), backend, "bias must be subtracted")
        try:
            backend.set_bias(np.array([np.nan] * 6))
        except InvalidInput:
            pass
        else:
            raise ContractViolation(f"{backend.name}: set_bias accepted NaN")
    elif isinstance(backend, Master):
        s = backend.read()
        _require(isinstance(s, MasterSample), backend, "read() must return a MasterSample")
        _check_time(backend, s.t)
        T = s.T_tracker_master
        _require(
            T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1]),
            backend,
            "pose must be a 4×4 transform",
        )
    elif isinstance(backend, Pedals):
        s = backend.read()
        _require(isinstance(s, PedalState), backend, "read() must return a PedalState")
        _check_time(backend, s.t)
        _require(
            all(isinstance(p, Pedal) for p in s.held), backend, "held pedals must be Pedal members"
        )
    elif isinstance(backend, Camera):
        f = backend.read()
        _require(isinstance(f, CameraFrame), backend, "read() must return a CameraFrame")
        _require(
            f.rgb.shape == (backend.height, backend.width, 3), backend, f"frame shape {f.rgb.shape}"
        )
    else:
        raise ContractViolation(f"{type(backend).__name__}: unknown backend role")

    if close:
        backend.close()
        backend.close()  # idempotent
        _require(backend.closed, backend, "closed must be True after close()")
        try:
            if isinstance(backend, JointActuators | ForceSensor | Master | Pedals | Camera):
                backend.read()
        except BackendClosed:
            pass
        else:
            raise ContractViolation(
                f"{backend.name}: read() after close() did not raise BackendClosed"
            )


def _check_blocks(b: ForceSensor, advance: Callable[[], None]) -> None:
    """``read_block``: the samples since the previous block read, oldest first, bounded."""
    newest = -math.inf
    for _ in range(2):
        blk = b.read_block(16)
        _require(isinstance(blk, WrenchBlock), b, "read_block() must return a WrenchBlock")
        n = len(blk)
        _require(
            blk.t.shape == (n,) and blk.wrench.shape == (n, 6) and blk.saturated.shape == (n,),
            b,
            f"a block of {n} samples needs times (n,), wrenches (n, 6) and flags (n,)",
        )
        _require(n <= 16, b, f"read_block(16) returned {n} samples")
        _require(np.all(np.isfinite(blk.wrench)), b, "block samples must be finite")
        if n:
            _require(
                bool(np.all(np.diff(blk.t) > 0)) and blk.t[0] > newest,
                b,
                f"block times must increase and follow the previous block's ({blk.t.tolist()})",
            )
            _check_time(b, float(blk.t[-1]))
            newest = float(blk.t[-1])
        _require(blk.dropped >= 0 and blk.lost >= 0, b, "dropped and lost must be >= 0")
        advance()
    try:
        b.read_block(0)
    except InvalidInput:
        pass
    else:
        raise ContractViolation(f"{b.name}: read_block(0) was accepted")


def _check_actuators(b: JointActuators, advance: Callable[[], None]) -> None:
    _require(len(b.joint_names) == b.dof > 0, b, "needs joint names")
    _require(np.all(b.lower < b.upper), b, "lower limits must be below upper limits")
    _require(np.all(b.velocity_limit > 0), b, "velocity limits must be positive")
    s = b.read()
    _require(isinstance(s, JointState), b, "read() must return a JointState")
    _check_time(b, s.t)
    for field in ("position", "velocity", "effort"):
        arr = getattr(s, field)
        _require(
            isinstance(arr, np.ndarray) and arr.shape == (b.dof,),
            b,
            f"{field} must have shape ({b.dof},)",
        )
    _require(np.all(np.isfinite(s.position)), b, "measured positions must be finite")
    if isinstance(b, Arm):
        _require(isinstance(s, ArmState), b, "an Arm must return ArmState")
    can_command = not isinstance(b, Arm) or (
        s.session is ArmSession.COMMANDING_ACTIVE  # type: ignore[attr-defined]
    )
    # bad commands are refused before they reach the device
    for bad, kind in (
        (np.full(b.dof + 1, 0.0), InvalidInput),
        (np.full(b.dof, np.nan), InvalidInput),
        (b.upper + 1.0, NotWithinLimits),
    ):
        try:
            b.command(bad)
        except (kind, DeviceFault):
            pass
        else:
            raise ContractViolation(f"{b.name}: command {bad.tolist()} was accepted")
    if can_command:
        hold = np.clip(s.position, b.lower, b.upper)
        b.command(hold)
        advance()
        s2 = b.read()
        _require(s2.t >= s.t, b, "measurement time went backwards")
        # a jump far beyond the velocity limit within one period is refused
        jump = hold.copy()
        i = 0
        span = b.upper[i] - b.lower[i]
        step = b.velocity_limit[i] * b.command_period * 50.0
        if step < span:
            jump[i] = hold[i] + step if hold[i] + step <= b.upper[i] else hold[i] - step
            try:
                b.command(jump)
            except NotWithinLimits:
                pass
            else:
                raise ContractViolation(
                    f"{b.name}: a step of {step:g} rad in one period was accepted"
                )
