"""The virtual RCM-based chain, the dual-step IK and the whole-chain baselines."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from i2snake.config.placement import load_placement
from i2snake.config.platform import load_platform
from i2snake.control.baselines import METHODS, WholeChainRcmIK
from i2snake.control.dls import pose_error
from i2snake.control.dual_step import DualStepIK, DualStepParams
from i2snake.control.rcm import (
    BASE_JOINTS,
    VirtualRcmChain,
    rcm_distance,
    rcm_plane_task,
    shaft_plane_intersection,
)
from i2snake.errors import InvalidInput
from i2snake.model.chain import rot_x, rot_y, rot_z
from i2snake.model.iiwa import ArmModel, PlatformModel, pose_matrix
from i2snake.model.snake import SnakeModel


@pytest.fixture(scope="module")
def world():
    platform = load_platform()
    pl = load_placement("ent")
    return {
        "platform": platform,
        "placement": pl,
        "T_wb": pose_matrix(pl.arm_base),
        "T_wr": pl.rcm.frame(),
        "arm": ArmModel(platform),
        "snake": SnakeModel(platform.snake),
        "pm": PlatformModel(platform),
    }


def _rand_qvir(chain: VirtualRcmChain, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(0.7 * chain.lower, 0.7 * chain.upper)


def test_virtual_chain_always_passes_through_the_rcm(world) -> None:
    rng = np.random.default_rng(0)
    T_root_rcm = np.linalg.inv(world["T_wb"]) @ world["T_wr"]
    chain = VirtualRcmChain(world["snake"], T_root_rcm)
    for _ in range(20):
        qv = _rand_qvir(chain, rng)
        T_p = chain.base_pose(qv[:4])
        assert rcm_distance(T_p, T_root_rcm[:3, 3]) < 1e-12
        # independent composition: T_rcm · Rx Ry Rz · Tz(d), then the snake's own FK
        T = np.eye(4)
        T[:3, :3] = rot_x(qv[0]) @ rot_y(qv[1]) @ rot_z(qv[2])
        T[:3, 3] = T[:3, 2] * qv[3]
        assert np.allclose(T_p, T_root_rcm @ T, atol=1e-13)
        T_tip = chain.tip_pose(qv)
        assert np.allclose(T_tip, T_p @ world["snake"].frame_pose(qv[4:], "tip"), atol=1e-12)


def _fd_pose_jacobian(f, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    J = np.empty((6, len(q)))
    for i in range(len(q)):
        dq = np.zeros(len(q))
        dq[i] = h
        A, B = f(q + dq), f(q - dq)
        J[:3, i] = (A[:3, 3] - B[:3, 3]) / (2 * h)
        J[3:, i] = pin.log3(A[:3, :3] @ B[:3, :3].T) / (2 * h)
    return J


def test_virtual_chain_jacobian_against_finite_differences(world) -> None:
    rng = np.random.default_rng(1)
    chain = VirtualRcmChain(world["snake"], world["T_wr"])
    for _ in range(3):
        qv = _rand_qvir(chain, rng)
        J = chain.jacobian(qv)
        J_fd = _fd_pose_jacobian(chain.tip_pose, qv)
        assert np.abs(J - J_fd).max() < 1e-7
        cols = VirtualRcmChain.columns(("insertion",))
        assert np.array_equal(chain.jacobian(qv, cols), J[:, cols])


def test_rcm_task_jacobian_against_finite_differences(world) -> None:
    pm = world["pm"]
    T_br = np.linalg.inv(world["T_wb"]) @ world["T_wr"]
    p, U, n = T_br[:3, 3], T_br[:3, :2], T_br[:3, 2]
    rng = np.random.default_rng(2)
    q0 = np.concatenate([world["placement"].arm_home, np.zeros(7)])

    def e_rcm(q):
        T = pm.frame_pose(q, "snake_base")
        return U.T @ (shaft_plane_intersection(T, p, n)[0] - p)

    for _ in range(3):
        q = q0 + 0.1 * rng.normal(size=14)
        e, J = rcm_plane_task(pm.frame_pose(q, "snake_base"), pm.jacobian(q, "snake_base"), p, U, n)
        assert np.allclose(e, e_rcm(q), atol=1e-15)
        h = 1e-6
        J_fd = np.column_stack(
            [
                (e_rcm(q + h * np.eye(14)[i]) - e_rcm(q - h * np.eye(14)[i])) / (2 * h)
                for i in range(14)
            ]
        )
        assert np.abs(J - J_fd).max() < 1e-7
        assert np.abs(J[:, 7:]).max() == 0.0  # the snake does not move its own base


def test_eq1_initial_base_reproduces_the_home_snake_base(world) -> None:
    ik = DualStepIK(
        world["platform"], world["T_wb"], world["T_wr"], arm=world["arm"], snake=world["snake"]
    )
    st = ik.initial_state(np.array(world["placement"].arm_home), np.zeros(7))
    assert st.q_base[3] == pytest.approx(world["placement"].insertion_home, abs=1e-6)
    assert np.abs(st.q_base[:3]).max() < 1e-6
    T_vir_p = world["T_wb"] @ ik.vchain.base_pose(st.q_base)
    assert np.allclose(T_vir_p, ik.snake_base_pose(st), atol=1e-6)


@pytest.mark.parametrize("joints", [("insertion",), BASE_JOINTS, ("ball_x", "insertion")])
def test_dual_step_converges_and_keeps_the_rcm(world, joints) -> None:
    p = DualStepParams(virtual_joints=joints)
    ik = DualStepIK(
        world["platform"], world["T_wb"], world["T_wr"], p, world["arm"], world["snake"]
    )
    st0 = ik.initial_state(np.array(world["placement"].arm_home), np.zeros(7))
    T0 = ik.tip_pose(st0)
    T_goal = T0.copy()
    T_goal[:3, 3] += world["T_wr"][:3, :3] @ np.array([0.01, -0.008, 0.03])
    T_goal[:3, :3] = pin.exp3(np.array([0.1, 0.05, 0.0])) @ T0[:3, :3]
    st1 = ik.step(st0, T_goal)
    e0 = np.linalg.norm(pose_error(T0, T_goal))
    e1 = np.linalg.norm(pose_error(ik.tip_pose(st1), T_goal))
    assert e1 < 0.2 * e0  # one iteration already does most of the way
    assert ik.rcm_error(st1) < 1e-9  # step (ii) solved the arm onto T_vir,p
    st, ok, _ = ik.solve(st0, T_goal, tol=1e-10)
    assert ok and ik.rcm_error(st) < 1e-10
    disabled = [i for i, n in enumerate(BASE_JOINTS) if n not in joints]
    assert np.allclose(st.q_base[disabled], st0.q_base[disabled])
    assert st.q.shape == (14,)


def test_dual_step_refuses_bad_input(world) -> None:
    ik = DualStepIK(
        world["platform"], world["T_wb"], world["T_wr"], arm=world["arm"], snake=world["snake"]
    )
    st = ik.initial_state(np.array(world["placement"].arm_home), np.zeros(7))
    T = ik.tip_pose(st)
    T[1, 3] = np.nan
    with pytest.raises(InvalidInput):
        ik.step(st, T)
    with pytest.raises(InvalidInput):
        ik.step(st, np.eye(3))


def _iterations_to_converge(world, method: str, limit: int) -> tuple[int, float]:
    """Iterations of ``method`` until the tip is within 1e-9 of a goal 3.2 cm away (or
    ``limit``), and the RCM error there."""
    bl = WholeChainRcmIK(world["pm"], world["T_wb"], world["T_wr"], method)
    q = np.concatenate([world["placement"].arm_home, np.zeros(7)])
    T_goal = bl.tip_pose(q)
    T_goal[:3, 3] += world["T_wr"][:3, :3] @ np.array([0.01, 0.005, 0.03])
    for it in range(1, limit + 1):
        q = bl.step(q, T_goal)
        if np.linalg.norm(pose_error(bl.tip_pose(q), T_goal)) < 1e-9:
            return it, bl.rcm_error(q)
    return limit + 1, bl.rcm_error(q)


@pytest.mark.parametrize("method", ["rcm_2d_orth_cart", "rcm_2d_orth_pri_cart_sec"])
def test_baselines_converge_with_the_rcm(world, method) -> None:
    it, rcm = _iterations_to_converge(world, method, 6)
    assert it <= 6 and rcm < 1e-9


def test_the_fixed_approach_baseline_converges_with_the_shaft_held(world) -> None:
    """Locke & Patel with the snake base's orientation held (the dual step's constraint):
    it reaches the goal with the RCM kept and the base turned by nothing, while the plain
    extended task reaches it by turning the base."""
    turned = {}
    for method in ("rcm_2d_orth_cart", "rcm_2d_orth_cart_fixed_approach"):
        bl = WholeChainRcmIK(world["pm"], world["T_wb"], world["T_wr"], method)
        q0 = np.concatenate([world["placement"].arm_home, np.zeros(7)])
        it, rcm = _iterations_to_converge(world, method, 6)
        assert it <= 6 and rcm < 1e-9
        q = q0
        T_goal = bl.tip_pose(q0)
        T_goal[:3, 3] += world["T_wr"][:3, :3] @ np.array([0.01, 0.005, 0.03])
        for _ in range(it):
            q = bl.step(q, T_goal)
        R0 = world["pm"].frame_pose(q0, "snake_base")[:3, :3]
        R = world["pm"].frame_pose(q, "snake_base")[:3, :3]
        turned[method] = float(np.linalg.norm(pin.log3(R0.T @ R)))
    assert turned["rcm_2d_orth_cart_fixed_approach"] < 1e-9
    assert turned["rcm_2d_orth_cart"] > 1e-3


def test_projected_task_priority_keeps_the_rcm_and_converges_slowly(world) -> None:
    """The projected form (P·J_tip^λ Δx, the primary's effect not compensated) keeps the RCM
    exact at every iteration but achieves only part of the tip task per iteration: the slow
    convergence the paper reports for RCM 2D Orth Pri Cart Sec (here ~800 iterations against
    3 for the compensated form, whose first step already meets both tasks to first order)."""
    fast, _ = _iterations_to_converge(world, "rcm_2d_orth_pri_cart_sec", 50)
    slow, rcm = _iterations_to_converge(world, "rcm_2d_orth_pri_cart_sec_projected", 3000)
    assert slow <= 3000, "the projected form does not converge"
    assert rcm < 1e-12
    assert slow >= 50 * fast


def test_rcm_distance_is_the_point_line_distance() -> None:
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    assert rcm_distance(T, [1.0, 2.0, 10.0]) == pytest.approx(0.0)
    assert rcm_distance(T, [4.0, 6.0, -5.0]) == pytest.approx(5.0)


def test_dual_step_unreachable_target_gives_bounded_finite_steps(world) -> None:
    dt = 1e-3
    p = DualStepParams(dt=dt)
    ik = DualStepIK(
        world["platform"], world["T_wb"], world["T_wr"], p, world["arm"], world["snake"]
    )
    st = ik.initial_state(np.array(world["placement"].arm_home), np.zeros(7))
    T = ik.tip_pose(st)
    T[:3, 3] += [1.5, -2.0, 1.0]  # metres away: unreachable
    for _ in range(5):
        new = ik.step(st, T)
        assert np.all(np.isfinite(new.q)) and np.all(np.isfinite(new.q_base))
        v_arm = np.abs(new.q_arm - st.q_arm) / dt
        v_snake = np.abs(new.q_snake - st.q_snake) / dt
        assert np.all(v_snake <= world["snake"].velocity_limit * (1 + 1e-9))
        assert np.all(v_arm <= p.arm_iterations * world["arm"].velocity_limit * (1 + 1e-9))
        st = new


def test_task_priority_keeps_the_rcm_where_the_extended_task_gives_way(world) -> None:
    """Unreachable tip target: Azimian (RCM primary) keeps the RCM; Locke & Patel (one
    extended task) trades RCM error for tip error."""
    from i2snake.control.baselines import BaselineParams
    from i2snake.control.dls import DlsParams

    rcm = {}
    for method in METHODS:
        params = BaselineParams(dls=DlsParams(mu0=1e-2, lambda_max=0.1), dt=0.01)
        bl = WholeChainRcmIK(world["pm"], world["T_wb"], world["T_wr"], method, params)
        q = np.concatenate([world["placement"].arm_home, np.zeros(7)])
        T = bl.tip_pose(q)
        T[:3, 3] += world["T_wr"][:3, :3] @ np.array([0.8, 0.6, 0.3])
        for _ in range(300):
            q = bl.step(q, T)
            assert np.all(np.isfinite(q))
        rcm[method] = bl.rcm_error(q)
    assert rcm["rcm_2d_orth_pri_cart_sec"] < 1e-3
    assert rcm["rcm_2d_orth_cart"] > 100 * rcm["rcm_2d_orth_pri_cart_sec"]


def _dual_step_numpy(ik, state, T_world_des):
    """Step (i) as the numpy expressions the compiled kernels replaced."""
    from i2snake.control import _kernels as K

    T_des = ik.T_base_world @ T_world_des
    qv = np.concatenate([state.q_base, state.q_snake])
    vc = ik.vchain
    J = pin.computeFrameJacobian(vc.model, vc.data, vc.C @ qv, vc.fid_tip, pin.LOCAL_WORLD_ALIGNED)
    J = J @ ik._Csel
    out = np.empty(len(ik.cols))
    T_cur = vc.data.oMf[vc.fid_tip].homogeneous
    K.jlm_pose_step(J, T_cur, T_des, qv[ik.cols], ik._cfg, ik._mask, ik._jlm, ik._pv, out)
    qv[ik.cols] = out
    T_vir_p = np.empty((4, 4))
    K.virtual_base_pose(vc.T_root_virb, qv[:4], T_vir_p)
    return qv, T_vir_p


@pytest.mark.parametrize("joints", [("insertion",), BASE_JOINTS])
def test_dual_step_kernels_are_the_numpy_steps(world, joints) -> None:
    ik = DualStepIK(
        world["platform"],
        world["T_wb"],
        world["T_wr"],
        DualStepParams(virtual_joints=joints, dt=1e-3),
        world["arm"],
        world["snake"],
    )
    st = ik.initial_state(np.array(world["placement"].arm_home), np.zeros(7))
    rng = np.random.default_rng(14)
    T0 = ik.tip_pose(st)
    for _ in range(30):
        T_goal = T0.copy()
        T_goal[:3, 3] += rng.normal(0, 0.01, 3)
        T_goal[:3, :3] = pin.exp3(rng.normal(0, 0.1, 3)) @ T0[:3, :3]
        qv, T_vir_p = _dual_step_numpy(ik, st, T_goal)
        st1 = ik.step(st, T_goal)
        np.testing.assert_allclose(np.concatenate([st1.q_base, st1.q_snake]), qv, atol=1e-14)
        np.testing.assert_allclose(ik.last_T_vir_p, T_vir_p, atol=1e-14)
        st = st1


@pytest.mark.parametrize("joints", [("insertion",), BASE_JOINTS])
def test_insertion_length_is_the_weighted_least_norm_step(world, joints) -> None:
    """Step (i) with insertion_length L is, computed independently from the virtual chain's
    tip poses (a finite-difference Jacobian and a KKT solve), the step of least
    Σ (dq_j / w_j)², w = L on the insertion and 1 elsewhere, that meets the task to first
    order — with the insertion alone (column 0) and with the whole ball joint (column 3);
    L = 1 is the plain step, and the smaller L, the less the step inserts."""
    from i2snake.control.dls import DlsParams
    from i2snake.control.jlm import JlmParams

    home = np.array(world["placement"].arm_home)
    q_snake = np.array([0.0, 0.3, -0.2, 0.25, 0.1, -0.3, 0.2])

    def make(L):  # undamped, no JLM, the decoupled Δx: the step is exactly the weighted solve
        p = DualStepParams(
            virtual_joints=joints,
            insertion_length=L,
            virtual=DlsParams(mu0=1e-14, error="pose"),
            jlm=JlmParams(enabled=False),
        )
        return DualStepIK(
            world["platform"], world["T_wb"], world["T_wr"], p, world["arm"], world["snake"]
        )

    ik1 = make(1.0)
    cols = ik1.cols
    st = ik1.initial_state(home, q_snake)
    T_goal = ik1.tip_pose(st)
    T_goal[:3, 3] += ik1.T_world_rcm[:3, :3] @ np.array([0.002, -0.001, 0.003])
    T_goal[:3, :3] = pin.exp3(np.array([0.01, -0.02, 0.015])) @ T_goal[:3, :3]
    T_goal_base = ik1.T_base_world @ T_goal
    qv0 = np.concatenate([st.q_base, st.q_snake])
    x0 = qv0[cols]
    n = len(cols)
    ins = list(cols).index(BASE_JOINTS.index("insertion"))

    def tip(x):  # the virtual chain's tip (arm base frame) with the enabled coordinates x
        qv = qv0.copy()
        qv[cols] = x
        return ik1.vchain.tip_pose(qv)

    h = 1e-6
    J = np.empty((6, n))
    for j in range(n):
        dx = np.zeros(n)
        dx[j] = h
        Tp, Tm = tip(x0 + dx), tip(x0 - dx)
        J[:3, j] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        J[3:, j] = pin.log3(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)
    e = pose_error(tip(x0), T_goal_base)
    shares = []
    for L in (1.0, 0.2, 0.03):
        st1 = make(L).step(st, T_goal)
        dx = np.concatenate([st1.q_base, st1.q_snake])[cols] - x0
        w = np.ones(n)
        w[ins] = L
        kkt = np.block([[np.diag(w**-2.0), J.T], [J, np.zeros((6, 6))]])  # min dxᵀW⁻²dx, J dx = e
        ref = np.linalg.solve(kkt, np.r_[np.zeros(n), e])[:n]
        np.testing.assert_allclose(dx, ref, atol=1e-6 * np.abs(ref).max())
        shares.append(abs(dx[ins]))
    assert shares[0] > shares[1] > shares[2]


def test_insertion_length_out_of_its_range_or_without_the_insertion_is_refused() -> None:
    from i2snake.config.schema import FieldProblem

    for bad in (0.0, -0.1, 1e-300, 11.0, float("nan"), None, "0.05", True):
        with pytest.raises(InvalidInput, match=r"insertion_length: expected a (finite )?number"):
            DualStepParams(insertion_length=bad)
    with pytest.raises(FieldProblem, match="insertion_length: weights the insertion joint"):
        DualStepParams(virtual_joints=(), insertion_length=0.05)
    DualStepParams(virtual_joints=(), insertion_length=1.0)  # the paper's metric: nothing to say


def test_snake_step_is_the_full_steps_snake(world) -> None:
    ik = DualStepIK(
        world["platform"], world["T_wb"], world["T_wr"], arm=world["arm"], snake=world["snake"]
    )
    st = ik.initial_state(np.array(world["placement"].arm_home), np.zeros(7))
    T = ik.tip_pose(st)
    T[:3, 3] += np.array([0.004, -0.003, 0.01])
    q_snake = ik.snake_step(st, T)
    assert np.array_equal(q_snake, ik.step(st, T).q_snake)


def test_rcm_distance_is_the_projection_formula() -> None:
    rng = np.random.default_rng(15)
    for _ in range(100):
        T = pin.SE3.Random().homogeneous
        p = rng.normal(0, 1, 3)
        z, r = T[:3, 2], p - T[:3, 3]
        assert rcm_distance(T, p) == pytest.approx(
            float(np.linalg.norm(r - z * (z @ r))), abs=1e-15
        )
    with pytest.raises(InvalidInput):
        rcm_distance(np.eye(4), np.zeros(2))


def test_a_moved_rcm_is_the_one_the_virtual_chain_pivots_about(world) -> None:
    """set_rcm (teleoperation after a global positioning): the chain is rebuilt on the new
    frame, so the solved shaft passes through the new point, not the old one."""
    ik = DualStepIK(world["platform"], world["T_wb"], world["T_wr"])
    q_arm = np.array(world["placement"].arm_home)
    T_sb = ik.snake_base_pose(ik.initial_state(q_arm, np.zeros(7)))
    T_new = world["T_wr"].copy()
    T_new[:3, 3] = T_sb[:3, 3] + 0.05 * T_sb[:3, 2] + np.array([0.0, 0.004, 0.0])
    ik.set_rcm(T_new)
    st0 = ik.initial_state(q_arm, np.zeros(7))
    T_goal = ik.tip_pose(st0)
    T_goal[:3, 3] += np.array([0.0, 0.01, 0.0])
    st, ok, _ = ik.solve(st0, T_goal, tol=1e-10)
    assert ok
    assert rcm_distance(ik.snake_base_pose(st), T_new[:3, 3]) < 1e-9
    assert rcm_distance(ik.snake_base_pose(st), world["T_wr"][:3, 3]) > 1e-3
    with pytest.raises(InvalidInput, match="finite 4×4 RCM frame"):
        ik.set_rcm(np.full((4, 4), np.nan))


@pytest.mark.parametrize("beta", [math.pi / 2 - 1e-7, -math.pi / 2 + 1e-6, 0.3])
def test_euler_xyz_recovers_the_angles_near_gimbal_lock(beta) -> None:
    """asin(R02) lost ~1e-9 rad at β → ±90°; the atan2 form keeps rounding."""
    from i2snake.control.rcm import euler_xyz

    R = pin.exp3(np.array([0.3, 0, 0])) @ pin.exp3(np.array([0, beta, 0]))
    R = R @ pin.exp3(np.array([0, 0, -0.2]))
    a, b, g = euler_xyz(R)
    assert abs(b - beta) < 1e-14 and abs(a - 0.3) < 1e-9 and abs(g + 0.2) < 1e-9
