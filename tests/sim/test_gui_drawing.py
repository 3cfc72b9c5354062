"""How the GUI loops draw the 3D view: one requested frame per 1/30 s of simulated time, and
never with PyBullet's rendering switched off (the window then shows the background alone:
the view flickered empty in 6 of 16 screenshots of ``teleop --gui`` under Xvfb).

The loops run here on a DIRECT world (no window): what is checked is what they ask PyBullet's
visualiser to do, recorded from ``configureDebugVisualizer``."""

from __future__ import annotations

import pybullet as pb
import pytest

import i2snake.sim as sim_pkg
from i2snake.sim import gui as gui_mod
from i2snake.sim.run import run_hold
from i2snake.sim.world import World


@pytest.fixture
def visualiser_calls(monkeypatch):
    """``(flag, value)`` of every ``configureDebugVisualizer`` call; no wall-clock pacing."""
    calls: list[tuple[int, int]] = []
    real = pb.configureDebugVisualizer

    def record(flag, value, *args, **kwargs):
        calls.append((flag, value))
        return real(flag, value, *args, **kwargs)

    monkeypatch.setattr(gui_mod.pb, "configureDebugVisualizer", record)
    monkeypatch.setattr(gui_mod.WallClock, "wait_until", lambda self, t: 0.0)
    return calls


def _check(calls: list[tuple[int, int]], steps: int, rate: float) -> None:
    assert (pb.COV_ENABLE_RENDERING, 0) not in calls, "rendering switched off: the view flickers"
    frames = calls.count((pb.COV_ENABLE_SINGLE_STEP_RENDERING, 1))
    expected = steps / round(rate / 30.0)  # one frame per 1/30 s of simulated time
    assert expected <= frames <= expected + 2, (frames, expected)


def test_sim_gui_requests_one_frame_per_thirtieth_and_never_blanks(ent, visualiser_calls):
    with World(ent) as w:
        summary = run_hold(w, 0.3, gui=True)
        _check(visualiser_calls, summary.steps, w.rate)


def test_teleop_gui_requests_one_frame_per_thirtieth_and_never_blanks(
    ent, visualiser_calls, monkeypatch
):
    from i2snake.runtime import gui_session

    monkeypatch.setattr(sim_pkg, "World", lambda scene, gui=False: World(scene))
    summary = gui_session._run_gui("ent", None, 0.3, -0.33, [])
    rate = ent.physics.rate
    _check(visualiser_calls, round(summary.duration_s * rate), rate)
