"""``i2snake teleop --master igtl://…``: the EM master over OpenIGTLink drives the simulated
snake (emulated PLUS Server on 127.0.0.1); an unreachable server is a one-line error."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from click.testing import CliRunner
from i2snake.cli import main

pytest.importorskip("pyigtl")  # the [hw] extra; the test extra installs it


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_server_is_a_one_line_error():
    res = CliRunner().invoke(
        main,
        [
            "teleop",
            "--headless",
            "--master",
            f"igtl://127.0.0.1:{_free_port()}",
            "--duration",
            "0.5",
        ],
    )
    assert res.exit_code == 1
    assert "no MasterToTracker transform from 127.0.0.1" in res.output
    assert "Traceback" not in res.output


def test_igtl_master_moves_the_tip():
    from i2snake.drivers.igtl.emulator import IgtlMasterEmulator

    emu = IgtlMasterEmulator(rate=100.0)
    stop = threading.Event()

    def hand() -> None:  # 20 mm towards the monitor over 1 s, after 0.5 s held still
        t0 = time.monotonic()
        while not stop.is_set():
            t = time.monotonic() - t0
            T = np.eye(4)
            T[2, 3] = 0.02 * min(max(t - 0.5, 0.0), 1.0)
            emu.set_pose(T)
            time.sleep(0.005)

    th = threading.Thread(target=hand, daemon=True)
    th.start()
    try:
        res = CliRunner().invoke(
            main,
            [
                "teleop",
                "--headless",
                "--master",
                f"igtl://127.0.0.1:{emu.port}",
                "--duration",
                "2.5",
                "--json",
            ],
        )
    finally:
        stop.set()
        th.join()
        emu.close()
    assert res.exit_code == 0, res.output
    import json

    doc = json.loads(res.stdout[res.stdout.index("{") :])
    assert doc["mode_seconds"]["teleop"] > 2.0
    assert doc["arm_travel_m"] == pytest.approx(
        0.3 * 0.02, abs=2e-3
    )  # scale 0.3: 6 mm of insertion
