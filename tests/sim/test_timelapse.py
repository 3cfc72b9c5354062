"""The time-lapse pictures of a recording (the paper's Figs. 5, 7, 8e–f): the platform is drawn
where the run had it, the projection lands where PyBullet renders, the earlier instants show in
the picture, and a recording that cannot be drawn leaves the plots as they were."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from i2snake.cli import main

from i2snake.recording.mcap_log import Recorder, RecordingError, read_recording
from i2snake.recording.timelapse import read_timelapses
from i2snake.resources import scenarios_dir
from i2snake.runtime.session import run_scenario
from i2snake.teleop.config import load_scenario

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def pushed(tmp_path_factory) -> Path:
    """A recording of the shipped global-positioning scenario (a 1.5 N push, 2.2 s)."""
    rec = tmp_path_factory.mktemp("timelapse") / "gp.mcap"
    run_scenario(load_scenario(scenarios_dir() / "global_positioning.yaml"), record=rec)
    return rec


def _copy_without(src: Path, dst: Path, topic: str) -> Path:
    """The recording ``src`` with every ``topic`` message left out."""
    rec = read_recording(src)
    with Recorder(dst, metadata=dict(rec.metadata)) as out:
        for m in rec.messages:
            if m.topic != topic:
                out.write(m.topic, m.t, m.data)
    return dst


def test_the_platform_is_drawn_where_the_run_had_it(pushed):
    """Posed from the recorded true joints, PyBullet's own tip frame is where the run's tip
    was at each instant (recorded by the live simulation, not recomputed)."""
    (lapse,) = read_timelapses(pushed)
    assert lapse.mode == "global" and lapse.source == "the simulator's true joints"
    a, b = lapse.episode
    assert lapse.times[0] == pytest.approx(a) and lapse.times[-1] <= b
    assert np.all(np.diff(lapse.times) > 0)
    np.testing.assert_allclose(lapse.tip_m, lapse.tip_recorded_m, rtol=0, atol=1e-9)
    # and the push moved it: S and G are apart (Fig. 7), by the recorded path's length
    moved = np.linalg.norm(lapse.tip_m[-1] - lapse.tip_m[0])
    assert moved > 0.05
    assert moved == pytest.approx(np.linalg.norm(lapse.path_m[-1] - lapse.path_m[0]), abs=2e-3)


def test_points_project_onto_the_pixels_pybullet_renders_them_at(ent):
    """The projection used to mark S, G and the paths agrees with PyBullet's renderer: each
    scenery box wholly in view has its pixels in the segmentation mask inside the projection
    of its corners, and reaching it."""
    from i2snake.model.chain import homogeneous
    from i2snake.sim import World
    from i2snake.sim._pybullet import pb
    from i2snake.sim.camera import project_points, render_layers, view_projection
    from i2snake.sim.world import matrix_from_quat_xyzw

    with World(ent) as w:
        c = w.client
        o = ent.camera.overview
        cam = (np.array(o.eye), np.array(o.target), np.array([0.0, 0.0, 1.0]), o.fov_y)
        cam = (*cam, o.width, o.height, 0.05, 10.0)
        _, _, ids = render_layers(c, *cam)
        view, proj = view_projection(c, *cam)
        checked = 0
        for i in range(pb.getNumBodies(physicsClientId=c)):
            body = pb.getBodyUniqueId(i, physicsClientId=c)
            shapes = pb.getVisualShapeData(body, physicsClientId=c)
            if body == w.robot or len(shapes) != 1 or shapes[0][2] != pb.GEOM_BOX:
                continue
            pos, quat = pb.getBasePositionAndOrientation(body, physicsClientId=c)
            T = homogeneous(matrix_from_quat_xyzw(quat), np.array(pos))
            half = 0.5 * np.array(shapes[0][3])  # (PyBullet gives a box's full extents)
            local = np.array([[x, y, z, 1.0] for x in (-1, 1) for y in (-1, 1)
                              for z in (-1, 1)]) * np.append(half, 1.0)  # fmt: skip
            corners = (T @ local.T).T[:, :3]
            px = project_points(corners, view, proj, o.width, o.height)
            if not (np.isfinite(px).all() and (px >= 0).all()):
                continue
            if not ((px[:, 0] < o.width).all() and (px[:, 1] < o.height).all()):
                continue  # partly out of view
            rows, cols = np.nonzero(ids == body)
            if len(rows) < 200:
                continue
            # every pixel of the body lies inside its projected box (a pixel's centre is at +0.5)
            assert cols.min() + 0.5 >= px[:, 0].min() - 1.0
            assert cols.max() + 0.5 <= px[:, 0].max() + 1.0
            assert rows.min() + 0.5 >= px[:, 1].min() - 1.0
            assert rows.max() + 0.5 <= px[:, 1].max() + 1.0
            # and reaches it, to a pixel and a half, on every side not hidden (the mount box's
            # top is under the robot's base: 1.2, 0.5, 12, 1.1 px here)
            gaps = [
                cols.min() + 0.5 - px[:, 0].min(),
                px[:, 0].max() - cols.max() - 0.5,
                rows.min() + 0.5 - px[:, 1].min(),
                px[:, 1].max() - rows.max() - 0.5,
            ]
            assert sum(abs(g) < 1.5 for g in gaps) >= 3, gaps
            checked += 1
        assert checked >= 1  # the scene has a body wholly in view to check against
        # a point behind the camera has no pixel
        behind = np.array(o.eye) + (np.array(o.eye) - np.array(o.target))
        assert np.isnan(project_points(behind, view, proj, o.width, o.height)).all()


def test_the_earlier_instants_show_in_the_picture(pushed):
    """The picture is the final scene with the earlier poses laid over it: it differs from
    the final scene only where the robot stood at some instant, and it does differ where
    only an earlier pose stood."""
    (lapse,) = read_timelapses(pushed, instants=4)
    k, h, w = lapse.robot_masks.shape
    assert k == 4 and lapse.image.shape == lapse.base_image.shape == (h, w, 3)
    changed = np.any(lapse.image != lapse.base_image, axis=2)
    anywhere = lapse.robot_masks.any(axis=0)
    assert changed.any()
    assert not (changed & ~anywhere).any()  # nothing is drawn where no pose stood
    earlier_only = lapse.robot_masks[:-1].any(axis=0) & ~lapse.robot_masks[-1]
    assert earlier_only.sum() > 200  # the push moved the arm: its earlier poses show
    assert changed[earlier_only].mean() > 0.9
    # S and G are apart in the picture
    assert np.linalg.norm(lapse.tip_px[0] - lapse.tip_px[-1]) > 5


def test_plot_writes_the_time_lapse_and_can_skip_it(pushed, tmp_path):
    out = CliRunner().invoke(main, ["plot", str(pushed), "--out", str(tmp_path / "a")])
    assert out.exit_code == 0, out.output
    names = [Path(p).name for p in out.output.split()]
    assert names[-1] == "timelapse_global.png" and "global.png" in names
    assert (tmp_path / "a" / "timelapse_global.png").stat().st_size > 10_000
    out = CliRunner().invoke(
        main, ["plot", str(pushed), "--out", str(tmp_path / "b"), "--no-timelapse"]
    )
    assert out.exit_code == 0, out.output
    assert not (tmp_path / "b" / "timelapse_global.png").exists()
    assert (tmp_path / "b" / "global.png").exists()


def test_a_run_without_ground_truth_is_drawn_from_the_measured_arm_and_commanded_snake(
    pushed, tmp_path
):
    """A run on the robot records no true joints: the iiwa is drawn where it was measured,
    the snake as commanded, and the picture says so."""
    bare = _copy_without(pushed, tmp_path / "robot.mcap", "/ground_truth")
    (lapse,) = read_timelapses(bare)
    assert "commanded" in lapse.source
    # the arm is the measured one, so the snake base is where the run had it; the tip is
    # off by what the tendons' backlash and stretch did (the ent scene's: millimetres)
    err = np.linalg.norm(lapse.tip_m - lapse.tip_recorded_m, axis=1)
    assert err.max() < 0.01
    (truth,) = read_timelapses(pushed)
    np.testing.assert_allclose(lapse.elbow_m, truth.elbow_m, rtol=0, atol=1e-9)


def test_a_recording_that_cannot_be_drawn_leaves_the_plots(pushed, tmp_path):
    """No scene stored (an older file): the plots are written and one line says why the
    time-lapse is not."""
    rec = read_recording(pushed)
    old = tmp_path / "old.mcap"
    with Recorder(old) as out:  # no metadata
        for m in rec.messages:
            out.write(m.topic, m.t, m.data)
    with pytest.raises(RecordingError, match="holds no scene"):
        read_timelapses(old)
    res = CliRunner().invoke(main, ["plot", str(old), "--out", str(tmp_path / "p")])
    assert res.exit_code == 0, res.output
    assert "warning: no time-lapse pictures:" in res.output
    assert "Traceback" not in res.output
    assert (tmp_path / "p" / "global.png").exists()


def test_a_recorded_scene_whose_mesh_is_gone_gives_one_line(pushed, tmp_path):
    """A user's phantom mesh is recorded by its path only: when that file is gone the
    time-lapse cannot be drawn, and says so in one line."""
    rec = read_recording(pushed)
    meta = dict(rec.metadata)
    meta["scene"] = dict(meta["scene"])
    meta["scene"]["phantom"] = dict(meta["scene"]["phantom"], mesh=str(tmp_path / "gone.obj"))
    moved = tmp_path / "moved.mcap"
    with Recorder(moved, metadata=meta) as out:
        for m in rec.messages:
            out.write(m.topic, m.t, m.data)
    with pytest.raises(RecordingError, match=r"gone\.obj") as err:
        read_timelapses(moved)
    assert "\n" not in str(err.value)
    res = CliRunner().invoke(main, ["plot", str(moved), "--out", str(tmp_path / "p")])
    assert res.exit_code == 0, res.output
    assert "warning: no time-lapse pictures:" in res.output and "gone.obj" in res.output


def test_a_pose_with_an_unknown_joint_is_left_out(pushed, tmp_path):
    """A joint recorded as null (a NaN) does not reach the renderer: the pose before it
    stands in, and the instant says so."""
    rec = read_recording(pushed)
    (lapse,) = read_timelapses(pushed)
    t_mid = lapse.times[2]
    nulled = tmp_path / "nan.mcap"
    with Recorder(nulled, metadata=dict(rec.metadata)) as out:
        for m in rec.messages:
            data = m.data
            if m.topic == "/ground_truth" and t_mid - 0.1 < m.t <= t_mid + 0.1:
                data = dict(data, arm_rad=[None] * 7)
            out.write(m.topic, m.t, data)
    (holed,) = read_timelapses(nulled)
    assert np.isfinite(holed.tip_m).all()
    assert f"{t_mid:.2f} s lost, drawn at the pose before" in holed.source
    np.testing.assert_allclose(holed.tip_m[[0, 1, 3, 4, 5]], lapse.tip_m[[0, 1, 3, 4, 5]])
