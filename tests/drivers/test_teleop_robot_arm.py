"""The arm on the robot path when its controller holds it or it does not follow: the runtime's
command follows the arm where it stands, so nothing moves by itself when commanding resumes.

The emulated devices are those of ``test_teleop_robot`` (the same ``Robot`` at a test
hardware file's loopback addresses); a hand thread injects the fault once the drives are
enabled and the F/T tare is done, and measures the emulated arm's joints."""

from __future__ import annotations

import threading
import time

import numpy as np

from drivers.test_teleop_robot import _teleop, robot_factory  # noqa: F401 (a fixture)

NO_PAYLOAD = (0.0, (0.0, 0.0, 0.0))  # (the Robot applies hand_wrench through its weigher)


def _after_the_tare(robot, fault, seconds: float = 0.3):
    """Run ``fault`` in a thread ``seconds`` after the control loop began (after the tare)."""

    def run():
        robot.wait_for_the_loop(seconds)
        fault()

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


def test_after_a_session_drop_the_arm_is_not_driven_back_to_its_old_command(robot_factory):  # noqa: F811
    """Global positioning, a 2 N push; the FRI session drops (the controller holds) and the
    arm is moved 0.1 rad on joint 1 meanwhile (braked elsewhere, jogged); the hand lets go.
    The emulated controller commands again by itself ~60 ms later.  Before, the runtime's
    command had stayed where it was, and the arm was driven back there at full joint speed
    (0.099 rad in ~70 ms, nobody at the handle).  Now the command follows the held arm."""
    from i2snake.drivers.fri import codec as fc

    robot = robot_factory(payload=NO_PAYLOAD)
    robot.press("global")
    seen: dict[str, float] = {}

    def fault():
        robot.hand_wrench = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
        time.sleep(0.6)
        with robot.arm._lock:
            robot.arm._abort("test: the session drops")
            robot.arm.q[0] += 0.1
            robot.arm.q_cmd = robot.arm.q.copy()
        robot.hand_wrench = np.zeros(6)
        end = time.monotonic() + 5
        while robot.arm.session is not fc.SessionState.COMMANDING_ACTIVE:
            if time.monotonic() > end:
                return
            time.sleep(0.001)
        q0 = robot.arm.q.copy()
        time.sleep(0.3)
        seen["after_resume"] = float(np.max(np.abs(robot.arm.q - q0)))

    th = _after_the_tare(robot, fault)
    res = _teleop("--hardware", str(robot.hardware), "--duration", "3", "--json")
    th.join(timeout=10)
    assert res.exit_code == 0, res.output
    assert "after_resume" in seen, "the emulated session never resumed"
    assert seen["after_resume"] < 1e-3, seen
    assert "the arm accepts commands again" in res.output, res.output


def test_a_blocked_arm_holds_and_does_not_jump_when_freed(robot_factory):  # noqa: F811
    """The emulated iiwa stands still for 0.5 s while FRI stays COMMANDING_ACTIVE (blocked)
    and a hand pushes 1 N in global positioning, then lets go as the arm is freed.  Before,
    nothing noticed: the command ran 0.13 rad ahead and the freed arm moved 0.142 rad by
    itself.  Now a joint more than safety.arm_tracking_max (0.03 rad) from its command holds
    the platform where the arm stands until the pedal is pressed again."""
    robot = robot_factory(payload=NO_PAYLOAD)
    robot.press("global")
    step = robot.arm._step_arm
    blocked = threading.Event()
    robot.arm._step_arm = lambda dt: None if blocked.is_set() else step(dt)
    seen: dict[str, float] = {}

    def fault():
        robot.hand_wrench = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        time.sleep(0.3)
        blocked.set()
        time.sleep(0.5)
        robot.hand_wrench = np.zeros(6)
        q0 = robot.arm.q.copy()
        blocked.clear()
        time.sleep(0.5)
        seen["after_free"] = float(np.max(np.abs(robot.arm.q - q0)))

    th = _after_the_tare(robot, fault)
    res = _teleop("--hardware", str(robot.hardware), "--duration", "3", "--json")
    th.join(timeout=10)
    assert res.exit_code == 0, res.output
    assert seen["after_free"] < 1e-3, seen
    assert "is blocked or not following" in res.output, res.output
