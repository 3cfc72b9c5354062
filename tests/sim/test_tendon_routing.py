"""``transmission.routing: tendons``: the simulated snake and its controller on the routed-
tendon motor map of :mod:`i2snake.model.tendons` (distal tendons cross the proximal joints),
end to end — against the decoupled default, on which the same motor command means something
else."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from i2snake.config.platform import load_platform
from i2snake.errors import ConfigError
from i2snake.model.tendons import TendonModel
from i2snake.resources import scenarios_dir
from i2snake.runtime.session import run_scenario, scene_for
from i2snake.sim.transmission import diagonal_map, tendon_map
from i2snake.sim.world import World
from i2snake.teleop.config import load_scenario

from .helpers import ideal

pytestmark = pytest.mark.sim


def _routed(scene):
    tr = dataclasses.replace(scene.transmission, routing="tendons")
    return dataclasses.replace(scene, transmission=tr)


def test_tendon_map_inverts_the_tendon_model_and_its_jacobian_is_the_derivative():
    snake = load_platform().snake
    cmap, tm = tendon_map(snake), TendonModel(snake)
    rng = np.random.default_rng(3)
    for q in rng.uniform(-0.8, 0.8, size=(20, 7)):
        phi = tm.motor_angles(q)
        assert np.abs(cmap.sections_from_motors(phi) - q).max() < 1e-11
        J = cmap.sections_jacobian(phi)
        h = 1e-6
        fd = np.column_stack(
            [
                (cmap.sections_from_motors(phi + h * e) - cmap.sections_from_motors(phi - h * e))
                / (2 * h)
                for e in np.eye(7)
            ]
        )
        assert np.abs(J - fd).max() < 1e-6


def test_routed_world_holds_what_its_map_commands_and_the_diagonal_command_does_not(ent):
    q = np.array([0.0, 0.6, 0.0, 0.0, 0.0, 0.3, 0.0])
    with World(_routed(ideal(ent, phantom=False))) as w:
        w.set_motor_command(w.capstan_map.motors_from_sections(q))
        w.run(1.0)
        assert np.abs(w.ground_truth_section_angles() - q).max() < 2e-3
        # the decoupled command for the same bend: the middle section bends back (the
        # proximal bend pulls the tendons that cross it) and the planes mix
        w.set_motor_command(diagonal_map(w.platform.snake).motors_from_sections(q))
        w.run(1.0)
        got = w.ground_truth_section_angles()
        assert got[3] < -0.5 and abs(got[2]) > 0.1, got


def test_teleoperation_on_the_routed_snake_tracks_its_command():
    """The shipped lookback scenario on a routed-tendon scene: the runtime takes the world's
    map, so the tip follows as on the decoupled one."""
    scenario = load_scenario(scenarios_dir() / "lookback_free.yaml")
    summary, verdict = run_scenario(scenario, scene=_routed(scene_for(scenario)))
    failed = [c for c in verdict.checks if not c[1]]
    assert not failed, failed
    assert summary.holds == 0


def test_the_real_drivers_refuse_a_routed_scene(monkeypatch):
    from i2snake.runtime import emulated_session

    scenario = load_scenario(scenarios_dir() / "lookback_free.yaml")
    routed = _routed(scene_for(scenario))
    monkeypatch.setattr(emulated_session, "scene_for", lambda sc: routed)
    with pytest.raises(ConfigError, match="simulator-only"):
        emulated_session.run_scenario_emulated(scenario)
