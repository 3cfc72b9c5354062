"""A child process for the stop-signal tests of ``test_teleop_robot.py``: the robot's emulators
and ``i2snake teleop --backend real --hardware DIR/robot.yaml ARGS…`` in one process (python-can's
virtual buses do not cross processes), so that a test can signal it as a user or a service
manager would.

Usage: ``robot_process.py DIR PEDAL [ARGS…]`` (PEDAL held from the start, or ``none``).  Writes
``DIR/enabled`` once the drives are enabled, ``DIR/signalled`` a line as each stop signal
reaches the handler, ``DIR/closes`` a line as each drive group's and the FRI session's close
starts and ends, and, after the command has ended (not if the process was killed),
``DIR/states``: each drive's CiA 402 state, one a line.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from test_teleop_robot import Robot, _hand


def main(d: Path, pedal: str, args: list[str]) -> None:
    robot = Robot(d, _hand(dx=0.02, period=2.0))
    from i2snake.drivers.epos2 import driver as epos2
    from i2snake.drivers.epos2.codec import State402
    from i2snake.drivers.fri import client as fri
    from i2snake.drivers.pedals import device

    device.EvdevSource = lambda path, grab: robot.pedals  # the foot switch is the queue
    if pedal != "none":
        robot.press(pedal)
    closes = (d / "closes").open("w", buffering=1)
    for cls, label in ((epos2.Epos2Axes, "EPOS2"), (fri.FriArm, "FRI")):

        def traced(self, _close=cls._close, label=label):
            closes.write(f"{label} start\n")
            _close(self)
            closes.write(f"{label} done\n")

        cls._close = traced

    def enabled():
        end = time.monotonic() + 60
        while robot.can.state(1) is not State402.OPERATION_ENABLED and time.monotonic() < end:
            time.sleep(0.005)
        (d / "enabled").write_text("1")

    threading.Thread(target=enabled, daemon=True).start()
    from i2snake.runtime import robot_session

    handle = robot_session.SafeStopSignals.handle
    # a raw descriptor, not a buffered file: the test sends the next signal as soon as it sees
    # this line, which can be before a buffered write() has returned, and the second handler's
    # write() inside the first raised "reentrant call inside BufferedWriter" (a CI flake)
    signalled = os.open(d / "signalled", os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND)

    def traced_handle(self, signum, frame):
        os.write(signalled, f"{signum}\n".encode())  # (the test waits for this line)
        return handle(self, signum, frame)

    robot_session.SafeStopSignals.handle = traced_handle
    from i2snake.cli import main as cli

    sys.argv = ["i2snake", "teleop", "--backend", "real", "--hardware", str(robot.hardware), *args]
    try:
        cli()
    finally:
        states = [robot.can.state(n).name for n in range(1, 8)]
        (d / "states").write_text("\n".join(states) + "\n")
        robot.close()


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2], sys.argv[3:])
