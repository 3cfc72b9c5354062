"""The F/T stream end to end in the simulator: 8 samples per 1 ms tick reach the admittance,
which takes each from its own time (zero-order hold at 8 kHz), so a push that starts inside
a tick moves the handle as Eq. 11 says for a push from that instant."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from i2snake.backends.base import BackendSet, ForceSensor, Wrench
from i2snake.config.scene import PedalPoint, WrenchPoint
from i2snake.control import AdmittanceParams
from i2snake.runtime.clock import SimClock
from i2snake.runtime.session import start_configuration
from i2snake.runtime.teleop import TeleopRuntime
from i2snake.sim import World
from i2snake.teleop.config import TeleopSettings

pytestmark = pytest.mark.sim

PUSH = np.array([0.0, 0.0, 2.0])  # [N], F/T frame
T_PUSH = 0.0105  # [s]: inside the tick from 10 to 11 ms


class NewestOnly(ForceSensor):
    """The sim sensor seen through a backend without blocks (the default hook: its newest
    sample, held over the tick — the loop before blocks)."""

    def __init__(self, inner):
        super().__init__("newest-only F/T")
        self.inner = inner

    def now(self):
        return self.inner.now()

    def _read(self) -> Wrench:
        return self.inner.read()


def _run_global(ent, ticks, *, newest_only=False, script=None):
    """Global positioning from the first tick with ``PUSH`` from ``T_PUSH`` (or the F/T
    ``script``); the admittance's travel along the push (world axes) after each tick, and the
    runtime."""
    if script is None:
        script = [WrenchPoint(t=0.0), WrenchPoint(t=T_PUSH, force=tuple(PUSH))]
    devices_cfg = dataclasses.replace(
        ent.devices,
        force_sensor=dataclasses.replace(ent.devices.force_sensor, script=script),
        pedals=dataclasses.replace(ent.devices.pedals, script=[PedalPoint(t=0.0, held=["global"])]),
    )
    scene = dataclasses.replace(
        ent, devices=devices_cfg, phantom=dataclasses.replace(ent.phantom, enabled=False)
    )
    with World(scene) as world:
        placement = world.scene.placement
        world.reset_state(start_configuration(world.platform, placement, -0.45, np.zeros(7)))
        sim = world.backends()
        ft = NewestOnly(sim.force_sensor) if newest_only else sim.force_sensor
        devices = BackendSet(
            snake=sim.snake,
            arm=sim.arm,
            force_sensor=ft,
            master=sim.master,
            pedals=sim.pedals,
            instruments=sim.instruments,
        )
        clock = SimClock(world.dt, world.step)
        rt = TeleopRuntime(
            world.platform, placement, devices, clock, TeleopSettings(), world.capstan_map
        )
        travel, direction, p0 = np.empty(ticks), None, None
        for k in range(ticks):
            rt.tick()
            if p0 is None:
                p0 = rt.admittance.position
                R = rt.T_world_base @ rt.arm.frame_pose(rt.q_arm_cmd, "ft_sensor")
                direction = R[:3, :3] @ PUSH / np.linalg.norm(PUSH)
            travel[k] = (rt.admittance.position - p0) @ direction
            clock.wait_next()
        return travel, rt


def test_eight_samples_per_tick_reach_the_loop(ent):
    _, rt = _run_global(ent, 40)
    sm = rt.summary
    assert sm.ft_samples == 8 * 39 and sm.ft_samples_dropped == 0 == sm.ft_samples_lost


def test_a_push_inside_a_tick_moves_the_handle_as_eq_11_says_for_a_push_then(ent):
    """Tick k ends at k ms (the block's read time); the push from 10.5 ms is in the samples
    from 10.5 ms on.  Eq. 11's travel for a push from t₀, F_eff = |F| − f_c once sliding,
    is F_eff/f·(s − τ(1 − e^(−s/τ))), s = t − t₀, τ = m/f; Tustin's trapezoid takes a step
    sampled at a step's time as from half a step earlier (t₀ = 10.475 ms).  Through a backend
    without blocks the push acts over the whole tick, from its first step at 10.05 ms:
    0.45 ms early, 58 µm too far after 60 ms."""
    ticks = 60
    p = AdmittanceParams()
    t = np.arange(ticks) * 1e-3
    tau = p.mass / p.damping
    f_eff = np.linalg.norm(PUSH) - p.coulomb

    def eq11(t0):
        s = np.maximum(t - t0, 0.0)
        return f_eff / p.damping * (s - tau * (1 - np.exp(-s / tau)))

    travel, _ = _run_global(ent, ticks)
    assert np.all(travel[:11] == 0.0) and travel[11] > 0.0  # nothing before the push
    assert np.abs(travel - eq11(T_PUSH - p.dt / 2)).max() < 5e-9
    travel_newest, _ = _run_global(ent, ticks, newest_only=True)
    assert np.abs(travel_newest - eq11(T_PUSH - p.dt / 2)).max() > 5e-5
    # the newest-sample hold: Eq. 11 for the push from the tick's first step (10.05 ms)
    assert np.abs(travel_newest - eq11(0.010 + p.dt / 2)).max() < 5e-9


def test_the_recording_counts_the_stream_and_the_summary_adds_it_up(tmp_path):
    """No pedal until 0.2 s (the sensor read every master period, 10 ms), then global
    positioning (every tick): every sample is taken once, none dropped."""
    from i2snake.recording.mcap_log import read_recording
    from i2snake.resources import scenarios_dir
    from i2snake.runtime.session import run_scenario
    from i2snake.teleop.config import load_scenario

    rec = tmp_path / "r.mcap"
    sc = load_scenario(scenarios_dir() / "global_positioning.yaml")
    summary, _ = run_scenario(sc, record=rec, duration=0.3)
    assert summary.mode_seconds["global"] == pytest.approx(0.1, abs=1.5e-3)
    msgs = read_recording(rec).topic("/wrench")
    assert len(msgs) == 30
    counts = [m.data["samples"] for m in msgs]
    # (the sample at 0 s was there before the loop: held into its first tick)
    assert counts[0] == 0 and counts[1:] == [80] * 29  # 8 kHz: 80 per 10 ms message
    assert all(m.data["dropped"] == 0 == m.data["lost"] for m in msgs)
    assert summary.ft_samples == 8 * 299 and summary.ft_samples_dropped == 0
    assert summary.contract()["ft_samples"] == summary.ft_samples


@pytest.mark.parametrize("newest_only", [False, True])
def test_a_saturated_sample_inside_a_tick_holds_the_platform(ent, newest_only):
    """One 8 kHz sample at 250 N (beyond the Mini40's 240 N) at 10.5 ms, inside a tick whose
    newest sample is back at 2 N: the loop sees it and holds; the newest-only loop missed it."""
    spike = [
        WrenchPoint(t=0.0, force=tuple(PUSH)),
        WrenchPoint(t=0.0105, force=(0.0, 0.0, 250.0)),
        WrenchPoint(t=0.0105 + 1 / 8000, force=tuple(PUSH)),
    ]
    _, rt = _run_global(ent, 20, newest_only=newest_only, script=spike)
    holds = [e.text for e in rt.events if e.kind == "hold"]
    if newest_only:
        assert holds == []
    else:
        assert len(holds) == 1 and holds[0].startswith("F/T saturated (|F| 250.0 N")
        assert any(e.kind == "force" and "back within" in e.text for e in rt.events)


def test_ft_samples_records_every_sample_the_loop_read_on_its_clock(tmp_path):
    """``teleop.record_ft_samples``: /wrench_samples holds every sample counted in the
    summary, once, 1/8000 s apart, each the scripted wrench at its own time (the scene's
    noise is 0), and the newest of each message is the /wrench message's sample."""
    from i2snake.recording.mcap_log import read_recording
    from i2snake.resources import scenarios_dir
    from i2snake.runtime.session import run_scenario
    from i2snake.teleop.config import load_scenario
    from i2snake.teleop.scripts import WrenchScript

    rec = tmp_path / "r.mcap"
    sc = load_scenario(scenarios_dir() / "global_positioning.yaml")
    sc = dataclasses.replace(sc, teleop=dataclasses.replace(sc.teleop, record_ft_samples=True))
    summary, _ = run_scenario(sc, record=rec, duration=0.5)  # the push ramps from 0.3 s
    r = read_recording(rec)
    msgs = r.topic("/wrench_samples")
    t = np.concatenate([m.data["t"] for m in msgs])
    f = np.concatenate([m.data["force_n"] for m in msgs])
    tau = np.concatenate([m.data["torque_nm"] for m in msgs])
    assert t.size == summary.ft_samples == 8 * 499
    assert np.allclose(np.diff(t), 1 / 8000, atol=2e-7)  # none twice, none missing
    script = WrenchScript.load(sc.path_of(sc.wrench))
    expected = np.array([script.at(ti) for ti in t])
    assert np.abs(f - expected[:, :3]).max() <= 5e-7 and np.abs(tau - expected[:, 3:]).max() <= 5e-7
    assert np.abs(expected[:, :3]).max() > 1.0  # a push is in it
    newest = {round(m.t, 6): m.data["force_n"] for m in r.topic("/wrench")}
    for m in msgs[:-1]:
        assert np.allclose(m.data["force_n"][-1], newest[round(m.t, 6)], atol=1e-6)
    # the samples read after the last /wrench (global positioning reads every tick) are
    # written when the run ends, not lost
    assert round(msgs[-1].t, 6) not in newest and msgs[-1].t == pytest.approx(0.5)


def test_ft_samples_without_a_recording_is_refused_in_one_line(tmp_path):
    from click.testing import CliRunner
    from i2snake.cli import main

    r = CliRunner().invoke(main, ["simulate", "global_positioning", "--ft-samples"])
    assert r.exit_code == 1 and "--ft-samples" in r.output and "--record" in r.output, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)
