"""The simulated world: scenes, determinism, tendons, contact, camera (PyBullet DIRECT)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from i2snake.config.scene import list_scenes
from i2snake.sim import World
from i2snake.sim.transmission import diagonal_ratio
from i2snake.sim.world import matrix_from_quat_xyzw
from sim.helpers import drive_motors, ideal

pytestmark = pytest.mark.sim


@pytest.mark.parametrize("name", list_scenes())
def test_every_scene_loads_and_steps_one_second(name):
    with World(name) as w:
        w.run(1.0)
        assert w.t == pytest.approx(1.0)
        q = w.ground_truth_half_joint_angles()
        assert np.all(np.isfinite(q))
        # the arm holds its home pose and the snake its home shape
        arm = w.arm_state()[0]
        assert np.abs(arm - np.array(w.scene.placement.arm_home)).max() < 1e-3
        assert (
            np.abs(w.ground_truth_section_angles() - np.array(w.scene.placement.snake_home)).max()
            < 2e-2
        )
        # holding still, no joint reaches a limit: the world added no joint stop
        assert w.joint_stops == []


def _scripted_run(scene, seed):
    rng = np.random.default_rng(7)
    with World(scene, seed=seed) as w:
        dev = w.backends()
        phi = dev.snake.read().position.copy()
        arm = dev.arm.read().position.copy()
        for _ in range(40):
            phi = (
                phi
                + rng.uniform(-1, 1, 7) * dev.snake.velocity_limit * dev.snake.command_period * 0.5
            )
            dev.snake.command(phi)
            arm = arm + rng.uniform(-1, 1, 7) * 1e-4
            for _ in range(10):
                dev.arm.command(arm)
                w.step()
        states = (
            w.ground_truth_half_joint_angles(),
            w.arm_state(),
            dev.force_sensor.read().vector,
            w.motor_position,
        )
    return states


def test_same_scene_and_seed_give_bit_identical_states(ent):
    import dataclasses

    sc = dataclasses.replace(
        ent,
        devices=dataclasses.replace(
            ent.devices, force_sensor=dataclasses.replace(ent.devices.force_sensor, noise=0.2)
        ),
    )
    a = _scripted_run(sc, seed=3)
    b = _scripted_run(sc, seed=3)
    assert np.array_equal(a[0], b[0])
    for x, y in zip(a[1], b[1], strict=True):
        assert np.array_equal(x, y)
    assert np.array_equal(a[2], b[2])
    assert np.array_equal(a[3], b[3])
    c = _scripted_run(sc, seed=4)  # the seed matters (sensor noise)
    assert not np.array_equal(a[2], c[2])


def test_compiled_tendon_step_matches_the_numpy_one(ent):
    # the world's one-call tendon step against the transmission's update/load and
    # _apply_snake_targets, with the scene's backlash and stretch, through motor moves,
    # a reversal inside the play and a hold
    worlds = [World(ent), World(ent)]
    worlds[1]._compiled_tendons = False
    try:
        phi0 = worlds[0].motor_position
        moves = [0.4, -0.05, 0.0, 0.25]  # [rad] on motors 1 and 5
        for dphi in moves:
            for w in worlds:
                cmd = w.motor_position
                cmd[[1, 5]] += (dphi, -dphi)
                w.set_motor_command(cmd)
                w.step(150)
            a, b = worlds
            assert np.allclose(
                a.ground_truth_half_joint_angles(), b.ground_truth_half_joint_angles(), atol=1e-12
            )
            assert np.allclose(
                a.ground_truth_section_targets(), b.ground_truth_section_targets(), atol=1e-14
            )
            assert np.allclose(a._v_target, b._v_target, atol=1e-12)
            assert np.allclose(
                a.transmission.ground_truth_tension, b.transmission.ground_truth_tension, atol=1e-12
            )
            assert np.allclose(
                a.transmission.ground_truth_play_position,
                b.transmission.ground_truth_play_position,
                atol=1e-12,
            )
        assert np.abs(worlds[0].motor_position - phi0).max() > 0.5  # they did move
        assert worlds[0]._snake_targets_moving == worlds[1]._snake_targets_moving
    finally:
        for w in worlds:
            w.close()


def test_without_backlash_snake_follows_section_angles_in_free_space(ent):
    q_target = np.array([0.2, 0.35, -0.25, 0.4, 0.3, -0.5, 0.45])
    with World(ideal(ent, phantom=False)) as w:
        drive_motors(w, w.capstan_map.motors_from_sections(q_target))
        q = w.ground_truth_section_angles()
        assert np.abs(q - q_target).max() < 1e-3
        # the rolling half joints stay coupled: each is a quarter of its section angle
        assert np.abs(w.ground_truth_half_joint_angles() - w.Cb @ q_target).max() < 1e-3
        # the encoders read motor angles through the capstan ratio, not joint angles
        k = diagonal_ratio(w.platform.snake)
        assert np.allclose(w.backends().snake.read().position, k * q_target)


def test_backlash_shows_a_deadband_on_direction_reversal(ent):
    play = 0.0004  # [m] tendon play of the proximal_A pair
    backlash = (0.0, play, 0.0, 0.0, 0.0, 0.0, 0.0)
    k = diagonal_ratio(ent.load_platform().snake)[1]
    r_c = ent.load_platform().snake.tendons.capstan_radius
    band = play / r_c  # deadband in motor angle [rad]
    with World(ideal(ent, phantom=False, backlash=backlash)) as w:
        phi = w.motor_position
        up = phi.copy()
        up[1] += 0.3
        drive_motors(w, up)
        q_up = w.ground_truth_section_angles()[1]
        # forward: the joint lags the motor by half the band
        assert q_up == pytest.approx((0.3 - band / 2) / k, abs=1e-3)
        back = up.copy()
        back[1] -= 0.6 * band  # a reversal smaller than the band: the joint does not move
        drive_motors(w, back)
        assert w.ground_truth_section_angles()[1] == pytest.approx(q_up, abs=2e-4)
        back2 = up.copy()
        back2[1] -= band + 0.1  # past the band: it moves by what exceeds it
        drive_motors(w, back2)
        assert w.ground_truth_section_angles()[1] == pytest.approx(q_up - 0.1 / k, abs=1e-3)
    with World(ideal(ent, phantom=False)) as w:  # without play the same reversal moves it
        up = w.motor_position
        up[1] += 0.3
        drive_motors(w, up)
        q_up = w.ground_truth_section_angles()[1]
        back = up.copy()
        back[1] -= 0.6 * band
        drive_motors(w, back)
        assert q_up - w.ground_truth_section_angles()[1] == pytest.approx(0.6 * band / k, abs=2e-4)


def test_a_joint_driven_past_its_limit_meets_its_stop(ent):
    """PyBullet has no joint stops until a joint reaches one (World._add_joint_stops): the
    iiwa's joint 7, commanded 20 mrad past its limit, stops at the limit."""
    with World(ent) as w:
        m = w._pin_model
        hi = m.upperPositionLimit[w._arm_in_all[6]]
        q = np.array(w.scene.placement.arm_home, dtype=float)
        q[6] = hi - 0.02
        w.reset_state(q_arm=q)
        assert w.joint_stops == []
        for _ in range(80):  # 0.5 rad/s, from 20 mrad inside the limit to 20 mrad past it
            q[6] += 0.0005
            w.set_arm_command(q)
            w.step(1)
        w.step(100)
        assert w.joint_stops == ["lbr_iiwa_joint_7"]
        # held at the limit, not at the command (the servo alone would land on it)
        assert abs(w.arm_state()[0][6] - hi) < 1e-6


def test_pushed_into_the_oesophagus_wall_the_snake_feels_deflects_and_barely_penetrates(ent):
    q_cmd = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.9, 0.0])  # distal section bent hard sideways
    with World(ideal(ent, phantom=True)) as w:
        assert w.contacts() == [] or max(c.force for c in w.contacts()) < 1e-6
        drive_motors(w, w.capstan_map.motors_from_sections(q_cmd))
        contacts = w.contacts()
        force = sum(c.force for c in contacts)
        assert force > 0.05, "the snake must press on the wall"
        assert any(c.body == "phantom" for c in contacts)
        assert any(c.link.startswith(("snake_vertebra", "instrument_")) for c in contacts)
        # it deflects: the body does not reach the commanded shape
        q = w.ground_truth_section_angles()
        assert q_cmd[5] - q[5] > 0.1
        assert max(c.penetration for c in contacts) < 1e-3
        # the motor currents show the load
        assert np.abs(w.backends().snake.read().effort).max() > 0.0


@pytest.mark.parametrize(("section", "bend"), [(1, -0.7), (3, 0.8), (4, 1.1), (6, -1.0)])
def test_a_section_pressed_into_the_wall_settles(ent, section, bend):
    """Any section bent into the oesophagus wall by saturated motors comes to rest against it.

    These presses blew up with the links' model inertia and no joint damping (sections spinning
    at PyBullet's 100 rad/s cap, up to 8 mm inside the wall; see physics.snake_inertia_scale
    and transmission.joint_damping in the scene).
    """
    q_cmd = np.zeros(7)
    q_cmd[section] = bend
    with World(ideal(ent, phantom=True)) as w:
        drive_motors(w, w.capstan_map.motors_from_sections(q_cmd))
        w.run(0.3)
        q = []
        for _ in range(100):
            w.step(1)
            q.append(w.ground_truth_half_joint_angles())
        q = np.array(q)
        contacts = w.contacts()
        assert sum(c.force for c in contacts) > 0.05, "it presses on the wall"
        assert max(c.penetration for c in contacts) < 1e-3
        # at rest against the wall: no joint swings by more than 0.1 rad over 100 ms
        assert (q.max(axis=0) - q.min(axis=0)).max() < 0.1
        assert np.abs(w.ground_truth_section_angles()).max() < 1.6


@pytest.mark.parametrize(("hinge", "angle"), [(0, -0.7), (2, -0.7)])
def test_an_instrument_pressed_into_the_wall_settles(ent, hinge, angle):
    """The same for an instrument bent into the wall from the bent tip (these two swung by
    0.45 rad peak to peak with the links' model inertia and no joint damping)."""
    q_cmd = np.zeros(7)
    q_cmd[5] = -0.6
    with World(ideal(ent, phantom=True)) as w:
        drive_motors(w, w.capstan_map.motors_from_sections(q_cmd))
        w.run(0.2)
        name, target = w.instrument_names[0], np.zeros(6)
        for x in np.linspace(0.0, angle, 100):
            target[hinge] = x
            w.set_instrument_command(name, target)
            w.step(3)
        w.run(0.2)
        q = []
        for _ in range(100):
            w.step(1)
            q.append(w.instrument_state(name)[0])
        q = np.array(q)
        touching = [c for c in w.contacts() if c.link.startswith(name)]
        assert sum(c.force for c in touching) > 0.05, "it presses on the wall"
        assert max(c.penetration for c in touching) < 1e-3
        assert (q.max(axis=0) - q.min(axis=0)).max() < 0.1


def test_the_contact_benchmark_reports_each_press(tmp_path):
    from i2snake.cli.sim_cmds import _plot_contact

    from i2snake.sim.run import bench_contact

    calls = []
    # one press (each costs 5–9 s of contact physics; the presses themselves are tested by
    # test_a_section_pressed_into_the_wall_settles): a bend beyond the section's limit
    res = bench_contact("ent", sections=(3,), bends=(-5.0,), progress=lambda i, n: calls.append(i))
    assert calls == [0] and res["presses"] == 1 and len(res["cases"]) == 1
    assert res["cases"][0]["bend_rad"] > -5.0  # clipped to the section's limit
    assert res["settled"] == 1
    assert res["swing_max_rad"] == max(c["swing_rad"] for c in res["cases"]) < 0.1
    assert 0.0 < res["penetration_max_m"] < 1e-3 and res["force_median_n"] > 0.05
    png = _plot_contact(tmp_path / "plots", res)
    assert Path(png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_tip_camera_inside_the_oesophagus(ent):
    with World(ent) as w:
        cam = w.backends().camera
        f1 = cam.read()
        assert f1.rgb.shape == (480, 640, 3) and f1.rgb.dtype == np.uint8
        assert f1.rgb.std() > 10.0, "the frame must not be uniform"
        # the tip looks into the lumen: everything it sees is closer than the far plane or dark
        tip = w.ground_truth_T_world("snake_tip")[:3, 3]
        rcm = w.T_world_rcm
        depth_in = (tip - rcm[:3, 3]) @ rcm[:3, 2]
        assert 0.15 < depth_in < 0.40  # past the upper oesophageal sphincter
        drive_motors(w, w.capstan_map.motors_from_sections(np.array([0.4, 0, 0, 0, 0, 0.15, 0.1])))
        f2 = cam.read()
        assert f2.t > f1.t
        assert np.abs(f2.rgb.astype(int) - f1.rgb.astype(int)).mean() > 2.0


def test_light_falls_off_with_depth():
    from i2snake.sim.camera import apply_light

    rgb = np.full((4, 4, 3), 200, dtype=np.uint8)
    near = apply_light(rgb, np.full((4, 4), 0.02), 1.0, 0.02, 0.0, 1.0, 0.15)
    far = apply_light(rgb, np.full((4, 4), 0.04), 1.0, 0.02, 0.0, 1.0, 0.15)
    assert far.mean() < near.mean() * 0.3  # ∝ 1/d²: twice as far, a quarter (plus the ray factor)
    assert apply_light(rgb, np.full((4, 4), 0.15), 1.0, 0.02, 0.0, 1.0, 0.15).max() == 0


def test_fk_of_the_sim_matches_pinocchio(ent):
    from i2snake.model.chain import homogeneous, rpy_matrix
    from i2snake.model.iiwa import PlatformModel

    with World(ideal(ent, phantom=False)) as w:
        q = np.concatenate([w.arm_state()[0], w.ground_truth_section_angles()])
        pm = PlatformModel(w.platform)
        base = w.scene.placement.arm_base
        T = homogeneous(rpy_matrix(base.rpy), base.xyz) @ pm.frame_pose(q, "snake_tip")
        assert np.allclose(w.ground_truth_T_world("snake_tip"), T, atol=1e-6)


def test_reset_state_teleports_consistently(ent):
    q = np.array([0.1, 0.2, -0.1, 0.15, 0.0, -0.2, 0.1])
    with World(ideal(ent, phantom=False)) as w:
        w.reset_state(q_snake=q)
        assert np.allclose(w.ground_truth_section_angles(), q, atol=1e-12)
        assert np.allclose(
            w.backends().snake.read().position, w.capstan_map.motors_from_sections(q)
        )
        w.run(0.3)  # and it stays there: motors, tendons and servos agree with the new state
        assert np.abs(w.ground_truth_section_angles() - q).max() < 1e-3


def test_a_world_starts_at_rest_with_its_tendons_loaded(ent):
    """The snake starts where its own weight holds it: with nothing commanded, nothing moves
    (the tendons used to start slack: the tip sagged 2 mm over a run's first 0.3 s)."""
    scene = dataclasses.replace(ent, phantom=dataclasses.replace(ent.phantom, enabled=False))
    assert any(c > 0 for c in scene.transmission.ground_truth_compliance)  # (they stretch)
    with World(scene) as w:
        for teleport in (None, np.array([0.1, 0.2, -0.1, 0.15, 0.0, -0.2, 0.1])):
            if teleport is not None:
                w.reset_state(q_snake=teleport)
            tip0 = w.link_frame("snake_tip").position
            w.run(0.3)
            assert np.linalg.norm(w.link_frame("snake_tip").position - tip0) < 1e-9
            # and it hangs on stretched tendons: off the angles the motors alone would give
            unloaded = w.capstan_map.sections_from_motors(w.motor_position)
            assert np.abs(w.ground_truth_section_angles() - unloaded).max() > 1e-5


def test_the_snake_holds_still_while_the_arm_moves_in_its_null_space(ent):
    """Joint 3 swept at up to 1 rad/s in the null space of the snake base's pose: the arm's
    joints move fast, the snake base does not, and so neither may the snake.  (The servo
    used to cancel the Coriolis forces of the arm's joint velocities with the snake's own; what
    the snake felt of the base was then only ``M_ba·a_arm``, and its tip swung by 23 µm.)"""
    from i2snake.control import ArmIK
    from i2snake.model.iiwa import ArmModel

    with World(ideal(ent, phantom=False)) as w:
        ik = ArmIK(ArmModel(w.platform), "snake_base")
        q = w.arm_state()[0]
        q_start, T_hold = q.copy(), ik.pose(q)
        base0, tip0 = w.link_frame("snake_base").position, w.link_frame("snake_tip").position
        base_drift = tip_drift = 0.0
        for k in range(int(0.8 / w.dt)):
            dq0 = np.zeros(7)
            dq0[2] = min(1.0, k * w.dt / 0.2) * w.dt  # 0.2 s ramp up to 1 rad/s
            q = ik.step(ik.step(q, T_hold, dq0), T_hold)
            w.set_arm_command(q)
            w.step(1)
            base_drift = max(
                base_drift, np.linalg.norm(w.link_frame("snake_base").position - base0)
            )
            tip_drift = max(tip_drift, np.linalg.norm(w.link_frame("snake_tip").position - tip0))
        moved = np.abs(w.arm_state()[0] - q_start)
        assert moved[2] > 0.3  # joint 3 did move, and joints 1 and 5 with it
        assert moved[0] > 0.2 and moved[4] > 0.1
        assert base_drift < 1e-8
        assert tip_drift < 1e-7


def test_a_base_accelerating_sideways_swings_the_snake_as_a_field_would(ent):
    """The snake base accelerates at a constant 2 m/s² across the snake, its orientation held:
    once the servo has settled, each half joint holds the inertial load of that acceleration,
    so its deflection from its target is that load over its stiffness — the torque a gravity
    field of −2 m/s² would put on it, computed by pinocchio at the final configuration."""
    import pinocchio as pin
    import pybullet as pb

    from i2snake.control import ArmIK
    from i2snake.model.chain import rpy_matrix
    from i2snake.model.iiwa import ArmModel

    with World(ideal(ent, phantom=False)) as w:
        arm = ArmModel(w.platform)
        ik = ArmIK(arm, "snake_base")
        R_wb = rpy_matrix(w.scene.placement.arm_base.rpy)  # world ← arm base
        q = w.arm_state()[0]
        T0 = ik.pose(q)
        axis = T0[:3, 2]  # the snake's axis, in the arm base frame
        side = np.cross(axis, [0.0, 0.0, 1.0])
        side /= np.linalg.norm(side)
        accel = 2.0  # [m/s²]
        for k in range(1, int(0.25 / w.dt) + 1):
            T = T0.copy()
            T[:3, 3] += 0.5 * accel * (k * w.dt) ** 2 * side
            res = ik.solve(q, T, tol=1e-12, max_iterations=20)
            assert res.converged
            q = res.q
            w.set_arm_command(q)
            w.step(1)
        a_world = R_wb @ (accel * side)
        assert np.linalg.norm(w.link_frame("snake_base").position - (R_wb @ T0[:3, 3])) > 0.05
        m = w._pin_model.copy()
        m.gravity.linear = R_wb.T @ -a_world  # the pseudo-gravity of the acceleration
        q_all = np.array([s[0] for s in pb.getJointStates(w.robot, w._all_idx)])
        load = pin.computeGeneralizedGravity(m, m.createData(), q_all)[w._snake_in_all]
        deflection = (q_all - w._q_target)[w._snake_in_all]
        expected = -load / w._body_servo.kp[np.searchsorted(w._body_servo.idx, w._snake_in_all)]
        peak = np.abs(expected).max()
        assert peak > 1e-4  # (a measurable swing: 0.38 mrad)
        loaded = np.abs(expected) > 0.1 * peak  # the joints bending across the acceleration
        assert loaded.sum() >= 6
        err = np.abs(deflection - expected)
        assert (err[loaded] < 0.02 * np.abs(expected[loaded])).all()  # (0.4 % here)
        assert err.max() < 0.05 * peak  # the rest barely move (2.4 % of the peak)


def test_link_frames_follow_steps_and_teleports(ent):
    import pybullet as pb

    from i2snake.model.chain import homogeneous, rpy_matrix
    from i2snake.model.iiwa import PlatformModel

    def fk(w):  # PyBullet's forward kinematics, recomputed now, of the link carrying the tip
        li, T = w.joints.frame["snake_tip"]  # (a frame folded into the last vertebra)
        st = pb.getLinkState(w.robot, li, computeForwardKinematics=True, physicsClientId=w.client)
        R = matrix_from_quat_xyzw(st[5])
        return np.array(st[4]) + R @ T[:3, 3], R @ T[:3, :3]

    with World(ideal(ent, phantom=False)) as w:
        pm = PlatformModel(w.platform)
        base = w.scene.placement.arm_base
        T_world_base = homogeneous(rpy_matrix(base.rpy), base.xyz)
        q_snake = np.array([0.3, -0.2, 0.2, 0.1, -0.1, 0.25, 0.0])
        w.step(10)
        w.reset_state(q_snake=q_snake)  # a teleport: the frames are those of the new state
        q = np.concatenate([w.arm_state()[0], w.ground_truth_section_angles()])
        T = T_world_base @ pm.frame_pose(q, "snake_tip")
        assert np.allclose(w.link_frame("snake_tip").T, T, atol=1e-6)
        cmd = w.motor_position
        cmd[2] += 0.3
        w.set_motor_command(cmd)
        for _ in range(5):  # while it moves, each step's frame is PyBullet's own, recomputed
            w.step(20)  # (read first: recomputing updates what PyBullet stores)
            frame = w.link_frame("snake_tip")
            p, R = fk(w)
            assert np.allclose(frame.position, p, atol=1e-12)
            assert np.allclose(frame.rotation, R, atol=1e-12)
        p_before, _ = fk(w)
        w.step(1)  # one step of the moving snake: the frame is that of the joints after it,
        frame = w.link_frame("snake_tip")  # not the one PyBullet stored before integrating
        p_after, _ = fk(w)
        assert np.allclose(frame.position, p_after, atol=1e-12)
        assert np.linalg.norm(frame.position - p_before) > 1e-7
        assert np.linalg.norm(frame.position - T[:3, 3]) > 1e-4  # (it did move)


def test_tip_camera_leaves_out_the_room_only_where_it_cannot_be_seen(ent):
    import pybullet as pb

    with World(ent) as w:
        colours = [vs[7] for vs in pb.getVisualShapeData(w.robot, physicsClientId=w.client)]
        cam = w.tip_camera
        assert cam.room_out_of_sight(cam.pose()[:3, 3])  # 33 cm down the closed lumen
        culled, _ = w.render_tip()
        cam.room_out_of_sight = lambda eye: False  # the same frame with the room drawn
        full, _ = w.render_tip()
        assert np.array_equal(culled, full)
        del cam.room_out_of_sight
        # just inside the mouth, and outside it, the room may be in the picture
        rcm = w.T_world_rcm
        assert not cam.room_out_of_sight(rcm[:3, 3] + 0.05 * rcm[:3, 2])
        assert not cam.room_out_of_sight(rcm[:3, 3] - 0.05 * rcm[:3, 2])
        # deep but through the wall (outside the lumen): not culled either
        assert not cam.room_out_of_sight(rcm[:3, 3] + 0.3 * rcm[:3, 2] + 0.05 * rcm[:3, 0])
        # the arm is left out with the room (it is outside the mouth), the snake is not
        w.render_tip()
        outside = set(w.links_outside_mouth())
        assert w.joints.link_index("handle") in outside and -1 in outside
        assert w.joints.link_index("snake_vertebra_12") not in outside
        alpha = {vs[1]: vs[7][3] for vs in pb.getVisualShapeData(w.robot, physicsClientId=w.client)}
        assert all(alpha[li] == 0.0 for li in outside if li in alpha)
        assert all(a > 0.0 for li, a in alpha.items() if li not in outside)
        # the overview, rendered after a culled tip frame, draws the room and the arm again
        w.render_overview()
        for body in w.room_bodies.values():
            assert pb.getVisualShapeData(body, physicsClientId=w.client)[0][7][3] > 0.0
        restored = [vs[7] for vs in pb.getVisualShapeData(w.robot, physicsClientId=w.client)]
        assert np.allclose(restored, colours)


def test_gui_runs_take_ctrl_c_and_sigterm_as_a_request_to_stop():
    import os
    import signal

    from i2snake.sim.gui import stop_requests

    before = signal.getsignal(signal.SIGINT)
    for first in (signal.SIGINT, signal.SIGTERM):
        with stop_requests() as stop:
            os.kill(os.getpid(), first)  # no KeyboardInterrupt, no termination: recorded
            for _ in range(100):  # (handlers run between bytecodes)
                if stop:
                    break
            assert stop == [first]
            with pytest.raises(KeyboardInterrupt):  # a second one: a loop that stopped checking
                os.kill(os.getpid(), signal.SIGTERM)
                for _ in range(100):
                    pass
        assert signal.getsignal(signal.SIGINT) is before  # restored


def test_sim_reports_the_largest_contact_force_and_arm_error_of_the_whole_run(tmp_path):
    """A lumen far narrower than the snake: the start is a hard collision that then eases.
    The run's maxima cannot shrink as it runs longer (they were the last step's values)."""
    import yaml

    from i2snake.resources import scenes_dir
    from i2snake.sim.run import run_hold

    data = yaml.safe_load((scenes_dir() / "ent.yaml").read_text())
    data["phantom"]["oral_cavity"].update(width=0.001, height=0.001)
    data["phantom"]["oesophagus"]["width"] = 0.001
    (tmp_path / "tight.yaml").write_text(yaml.safe_dump(data))
    runs = []
    for duration in (0.002, 0.05):
        with World(tmp_path / "tight.yaml") as w:
            runs.append(run_hold(w, duration))
    short, long = runs
    assert short.max_contact_force > 10.0  # the collision is there from the first steps
    assert long.max_contact_force >= short.max_contact_force
    assert long.max_arm_error >= short.max_arm_error
    # so hard that the arm's collision stop trips: said, and the run goes on holding
    assert "collision stop" in long.arm_stopped and long.steps == round(0.05 * 1000)


def test_the_keyboard_master_moves_along_the_monitor_axes(ent, monkeypatch):
    """Right → +x (image right), Down → +y (image down), r → +z (into the screen), at a hand's
    speed in wall time; the arrows were turned 90° (Right moved the master up)."""
    import types

    from i2snake.sim import gui
    from i2snake.sim._pybullet import pb

    world = World(ent)
    face = gui.Gui(world)
    clock = iter([10.0, 10.1])
    monkeypatch.setattr(gui, "time", types.SimpleNamespace(perf_counter=lambda: next(clock)))
    held = {pb.B3G_RIGHT_ARROW: pb.KEY_IS_DOWN, pb.B3G_DOWN_ARROW: pb.KEY_IS_DOWN}
    held[ord("r")] = pb.KEY_IS_DOWN
    monkeypatch.setattr(pb, "getKeyboardEvents", lambda physicsClientId=0: held)
    face.poll_keys()
    face.poll_keys()
    step = gui.MASTER_SPEED * 0.1
    np.testing.assert_allclose(world.backends().master.manual.xyz, [step, step, step], atol=1e-12)
    world.close()


def test_a_tap_of_a_key_between_two_reads_counts_once():
    """PyBullet reports a key pressed and released between two reads only as released."""
    from i2snake.runtime.gui_session import key_press
    from i2snake.sim._pybullet import pb

    down, trig, rel = pb.KEY_IS_DOWN, pb.KEY_WAS_TRIGGERED, pb.KEY_WAS_RELEASED
    presses, was = 0, False
    for state in (trig | down, down, down, rel, 0, rel, 0, trig | rel, 0):  # hold, tap, tap
        pressed, was = key_press(state, was)
        presses += pressed
    assert presses == 3


def _press_the_snake_base_on_the_phantom(world, steps=3000):
    """Joint 2 forward 0.03 rad over 1.5 s, then held: the snake's base settles against the
    mouth with ~20 N·m at joint 4 (under the 30 N·m collision stop)."""
    arm = world.backends().arm
    q0 = arm.read().position
    for k in range(steps):
        q = q0.copy()
        q[1] += min(k, 1500) * 2e-5
        arm.command(q)
        world.step(1)


def test_the_external_torque_of_contacts_is_what_the_servo_holds_and_what_pinocchio_says(ent):
    """The arm's external torque from the platform's contacts, against two independent
    computations: (1) physics — held still against the phantom, the servo applies gravity
    less the contacts' torque, so gravity (pinocchio's model) less the measured torque is the
    external torque; (2) kinematics — Σ J_pᵀ f with pinocchio's point Jacobian of each
    contact's link, in the arm's base frame."""
    import pinocchio as pin
    import pybullet as pb

    from i2snake.model.chain import homogeneous, rpy_matrix

    with World(ent) as w:
        _press_the_snake_base_on_the_phantom(w)
        tau, link = w.arm_external_torque()
        assert link.startswith("snake_") and np.abs(tau).max() > 10.0, (tau, link)
        m = w._pin_model
        d = m.createData()
        q = w._q_last.copy()
        g = pin.computeGeneralizedGravity(m, d, q)[w._arm_in_all]
        measured = w.backends().arm.read().effort
        assert np.abs(tau - (g - measured)).max() < 0.2, (tau, g - measured)

        pb_ = w.scene.placement.arm_base
        T_base_world = np.linalg.inv(homogeneous(rpy_matrix(pb_.rpy), np.array(pb_.xyz)))
        # the joints as PyBullet holds them now (_q_last is the servo's copy, a step old)
        now = pb.getJointStates(w.robot, w._all_idx, physicsClientId=w.client)
        q = np.array([s[0] for s in now])
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        ref = np.zeros(7)
        n = 0
        for cp in pb.getContactPoints(w.robot, physicsClientId=w.client):
            if cp[2] == w.robot:
                continue
            fid = m.getFrameId(w.joints.link_names[cp[3]])
            J = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
            p = T_base_world[:3, :3] @ np.asarray(cp[5]) + T_base_world[:3, 3]
            f = T_base_world[:3, :3] @ (
                cp[9] * np.asarray(cp[7])
                + cp[10] * np.asarray(cp[11])
                + cp[12] * np.asarray(cp[13])
            )
            r = p - d.oMf[fid].translation
            Jp = J[:3] - pin.skew(r) @ J[3:]  # the point's linear Jacobian
            ref += (Jp.T @ f)[w._arm_in_all]
            n += 1
        assert n >= 3
        # (2.4e-6 N·m of 21: PyBullet's and pinocchio's frames of the same URDF agree to ~1e-7)
        assert np.abs(tau - ref).max() < 1e-6 * np.abs(ref).max(), (tau, ref)


def test_ctrl_c_ends_a_headless_sim_with_its_summary(monkeypatch):
    """Under the command line (``i2snake sim``), as in the GUI: the run ends at the signal with
    its summary, which says so.  It printed only 'Aborted!'."""
    import os
    import signal

    from i2snake.runtime import clock
    from i2snake.sim.run import run_hold

    monkeypatch.setattr(clock, "CLEAN_STOPS", [True])  # what `i2snake …` sets for its command
    handler = signal.getsignal(signal.SIGINT)
    with World("ent") as w:
        step = w.step

        def stepped():
            step()
            if w.steps == 300:
                os.kill(os.getpid(), signal.SIGINT)

        monkeypatch.setattr(w, "step", stepped)
        s = run_hold(w, 5.0)
    assert s.stopped == "SIGINT"
    assert 0.299 <= s.sim_time <= 0.302 and s.steps == round(s.sim_time * w.rate)
    assert signal.getsignal(signal.SIGINT) is handler  # put back
