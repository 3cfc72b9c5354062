"""The iiwa IK step (Eq. 15) and collision prevention (Eq. 16)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from i2snake.config.placement import load_placement
from i2snake.config.platform import load_platform
from i2snake.control.nullspace import (
    ArmIK,
    CollisionPrevention,
    elbow_force_map,
    force_to_joint_velocity,
    immobile_joints,
)
from i2snake.errors import InvalidInput, NameNotFound
from i2snake.model.iiwa import ArmModel


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel(load_platform())


@pytest.fixture(scope="module")
def q_home() -> np.ndarray:
    return np.array(load_placement("ent").arm_home)


def _random_q(arm: ArmModel, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(0.6 * arm.lower, 0.6 * arm.upper)


def test_null_space_motion_leaves_the_pose_fixed(arm: ArmModel, q_home: np.ndarray) -> None:
    ik = ArmIK(arm)
    T0 = ik.pose(q_home)
    rng = np.random.default_rng(0)
    q = q_home.copy()
    dq0 = 2e-3 * rng.normal(size=7)
    for _ in range(200):
        q = ik.step(q, T0, dq0)  # closed loop on the frozen pose
        q = ik.step(q, T0)
    assert np.linalg.norm(q - q_home) > 0.05  # it did move
    T = ik.pose(q)
    assert np.linalg.norm(T[:3, 3] - T0[:3, 3]) < 1e-9
    assert np.linalg.norm(pin.log3(T[:3, :3] @ T0[:3, :3].T)) < 1e-9


def test_exact_projector_of_the_arm_task(arm: ArmModel) -> None:
    ik = ArmIK(arm)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = _random_q(arm, rng)
        N = ik.projector(q)
        J = ik.jacobian(q)
        assert np.abs(J @ N).max() < 1e-11
        assert np.trace(N) == pytest.approx(1.0, abs=1e-9)  # 7 joints, 6-D task


def test_joint_4_cannot_move_in_the_null_space(arm: ArmModel, q_home: np.ndarray) -> None:
    """Self-motion of the iiwa turns the elbow about the shoulder–wrist line: joint 4 is
    fixed (the paper's observation in Fig. 8b)."""
    ik = ArmIK(arm)
    assert ik.immobile_joints(q_home) == ["lbr_iiwa_joint_4"]
    rng = np.random.default_rng(2)
    for _ in range(3):
        N = ik.projector(_random_q(arm, rng))
        assert immobile_joints(N) == [3]
        assert np.abs(N[3]).max() < 1e-9


def test_eq16_moves_joint_3_in_the_commanded_direction(arm: ArmModel, q_home: np.ndarray) -> None:
    ik = ArmIK(arm, dt=1e-3)
    T_fm = elbow_force_map(ik, q_home)
    T0 = ik.pose(q_home)
    for sign in (1.0, -1.0):
        cp = CollisionPrevention(ik, T_fm, k=0.2)
        cp.start(q_home)
        q = q_home.copy()
        F = sign * 3.0 * T_fm.reshape(3)
        e0 = arm.elbow_position(q_home)
        for _ in range(300):
            q = cp.step(q, F, 1e-3)
        assert sign * (q[2] - q_home[2]) > 0.05
        T = ik.pose(q)
        assert np.linalg.norm(T[:3, 3] - T0[:3, 3]) < 1e-9
        assert np.linalg.norm(pin.log3(T[:3, :3] @ T0[:3, :3].T)) < 1e-9
        assert abs(q[3] - q_home[3]) < 1e-9  # joint 4 stays
        moved = arm.elbow_position(q) - e0
        # pushing along T_fm moves the elbow that way
        assert sign * (moved @ T_fm.reshape(3)) > 0.0


def test_eq16_general_form() -> None:
    T_fm = np.zeros((7, 3))
    T_fm[2] = [1.0, 0.0, 0.0]
    T_fm[0] = [0.0, 0.5, 0.0]
    v = force_to_joint_velocity(np.array([2.0, 4.0, 1.0]), T_fm, k=0.1)
    assert np.allclose(v, [0.2, 0, 0.2, 0, 0, 0, 0])
    assert force_to_joint_velocity([2.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.5) == pytest.approx([1.0])
    with pytest.raises(InvalidInput):
        force_to_joint_velocity([np.nan, 0, 0], [1.0, 0, 0], 1.0)


def test_collision_prevention_rejects_unknown_joint(arm: ArmModel) -> None:
    with pytest.raises(NameNotFound):
        CollisionPrevention(ArmIK(arm), np.ones((1, 3)), 1.0, joint="elbow")


def test_collision_prevention_rejects_a_negative_gain_and_corrections(arm: ArmModel) -> None:
    # k < 0 drove the elbow into the push (the map's sign is the geometry's)
    with pytest.raises(InvalidInput, match="moves the elbow into the push"):
        CollisionPrevention(ArmIK(arm), np.ones((1, 3)), -0.3)
    with pytest.raises(InvalidInput, match="corrections: expected >= 0, got -1"):
        CollisionPrevention(ArmIK(arm), np.ones((1, 3)), 0.3, corrections=-1)
    CollisionPrevention(ArmIK(arm), np.ones((1, 3)), 0.0)  # k = 0: it holds still


def test_solve_reaches_a_random_reachable_pose(arm: ArmModel) -> None:
    ik = ArmIK(arm)
    rng = np.random.default_rng(3)
    q_goal = _random_q(arm, rng)
    q_start = q_goal + 0.15 * rng.normal(size=7)
    r = ik.solve(q_start, ik.pose(q_goal), tol=1e-10)
    assert r.converged and r.position_error_m < 1e-10 and r.orientation_error_rad < 1e-10


def test_singular_and_unreachable_targets_give_bounded_finite_steps(arm: ArmModel) -> None:
    dt = 1e-3
    ik = ArmIK(arm, dt=dt)
    q = np.zeros(7)  # stretched upright: singular
    T = ik.pose(q)
    T[:3, 3] += [2.0, -1.0, 3.0]  # far out of reach
    for q_try in (q, np.array([0.0, 0.0, 0.0, 1e-6, 0.0, 1e-6, 0.0])):
        q_new = ik.step(q_try, T)
        assert np.all(np.isfinite(q_new))
        assert np.all(np.abs(q_new - q_try) <= arm.velocity_limit * dt * (1 + 1e-12))
    ik_free = ArmIK(arm)  # no velocity limit: the damping alone bounds the step
    q_new = ik_free.step(np.zeros(7), T)
    assert np.all(np.isfinite(q_new))
    assert np.linalg.norm(q_new) < 100.0
    assert np.all(q_new <= arm.upper + 1e-12) and np.all(q_new >= arm.lower - 1e-12)


def test_non_finite_input_is_refused(arm: ArmModel, q_home: np.ndarray) -> None:
    ik = ArmIK(arm)
    T = ik.pose(q_home)
    bad = q_home.copy()
    bad[2] = np.nan
    with pytest.raises(InvalidInput):
        ik.step(bad, T)
    T[0, 3] = np.inf
    with pytest.raises(InvalidInput):
        ik.step(q_home, T)
    with pytest.raises(InvalidInput):
        ik.step(q_home[:6], T)


@pytest.mark.parametrize("general", [False, True])
def test_collision_prevention_step_is_eq16_times_dt_bit_for_bit(
    arm: ArmModel, q_home: np.ndarray, general: bool
) -> None:
    """The step computes ``joint_velocity(F)·dt`` inline (the map and gain checked once): the
    same joint positions as the iteration written out, and a non-finite force still raises."""
    ik = ArmIK(arm, dt=1e-3)
    T_fm = elbow_force_map(ik, q_home)
    if general:
        T_fm = np.vstack([T_fm] * 7) * np.linspace(0.1, 1.0, 7)[:, None]
    cp = CollisionPrevention(ik, T_fm, k=0.2)
    cp.start(q_home)
    q_a = q_b = q_home.copy()
    F = 2.5 * np.array([0.3, -0.8, 0.5])
    for _ in range(50):
        q_a = cp.step(q_a, F, 1e-3)
        q_b = ik.step(ik.step(q_b, cp.T_ref, cp.joint_velocity(F) * 1e-3), cp.T_ref)
        assert np.array_equal(q_a, q_b)
    with pytest.raises(InvalidInput):
        cp.step(q_a, [np.nan, 0.0, 0.0], 1e-3)
    with pytest.raises(InvalidInput):
        CollisionPrevention(ik, np.array([[np.nan, 0.0, 0.0]]), 1.0)
    for wrong in (np.zeros(6), np.zeros(2), np.zeros((2, 3))):  # e.g. the 6-D handle wrench
        with pytest.raises(InvalidInput, match="3 values"):
            cp.step(q_a, wrong, 1e-3)
        with pytest.raises(InvalidInput, match="3 values"):
            cp.joint_velocity(wrong)


def test_collision_prevention_deadband(arm: ArmModel, q_home: np.ndarray) -> None:
    """A force within the deadband moves nothing (a sensor's bias with the hands off); a larger
    one acts as the force shortened by the deadband along itself, so the response is
    continuous at the threshold; a non-finite force still raises; a negative deadband is
    refused."""
    ik = ArmIK(arm, dt=1e-3)
    T_fm = elbow_force_map(ik, q_home)
    d = 0.1
    cp = CollisionPrevention(ik, T_fm, k=0.3, deadband=d)
    plain = CollisionPrevention(ik, T_fm, k=0.3)
    cp.start(q_home)
    plain.start(q_home)
    u = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    bias = 0.05 * u
    assert np.abs(plain.joint_velocity(bias)).max() > 1e-3  # Eq. 16 alone moves on a bias
    q = q_home.copy()
    for _ in range(200):
        q = cp.step(q, bias, 1e-3)
    assert np.abs(q - q_home).max() < 1e-12  # (the held pose's corrections only)
    assert not cp.joint_velocity(d * u).any()
    F = 2.5 * u
    np.testing.assert_allclose(
        cp.joint_velocity(F), plain.joint_velocity((2.5 - d) * u), rtol=1e-12, atol=0.0
    )
    near = cp.joint_velocity((d + 1e-6) * u)
    assert 0.0 < np.abs(near).max() < 1e-6  # no step at the threshold
    with pytest.raises(InvalidInput):
        cp.step(q_home, [np.nan, 0.0, 0.0], 1e-3)
    with pytest.raises(InvalidInput):
        cp.joint_velocity([np.inf, 0.0, 0.0])
    for wrong in (-0.1, float("nan"), float("inf")):
        with pytest.raises(InvalidInput, match="deadband"):
            CollisionPrevention(ik, T_fm, k=0.3, deadband=wrong)
