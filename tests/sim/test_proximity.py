"""Proximity culling of the phantom's contact tests, and Bullet's broadphase margin: both only
make the step cheaper — the distances are Bullet's own, and the physics is the same bit for
bit."""

from __future__ import annotations

import dataclasses
from itertools import chain

import numpy as np
import pytest

from i2snake.sim import World
from i2snake.sim._pybullet import (
    BULLET_BROADPHASE_MARGIN,
    broadphase_margin,
    pb,
    set_broadphase_margin,
)
from i2snake.sim.proximity import (
    ProximityFilter,
    _segment_segment_d2,
    segment_triangle_distance,
)
from sim.helpers import drive_motors, ideal

pytestmark = pytest.mark.sim

BEND = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.9, 0.0])  # the wall-push test's distal bend


def _reach(scene, reach):
    return dataclasses.replace(
        scene, physics=dataclasses.replace(scene.physics, proximity_reach=reach)
    )


def _states(w):
    st = pb.getLinkStates(
        w.robot, w._proximity_links, computeForwardKinematics=True, physicsClientId=w.client
    )
    return np.fromiter(chain.from_iterable(s[0] + s[1] for s in st), float)


def _bullet_distance(w, link):
    bodies = [w.phantom_body, *w.obstacle_bodies]
    points = [
        p[8]
        for b in bodies
        for p in pb.getClosestPoints(w.robot, b, 0.05, linkIndexA=link, physicsClientId=w.client)
    ]
    return min(points, default=np.inf)


def test_segment_triangle_distance_against_dense_sampling():
    rng = np.random.default_rng(1)
    x, y = np.empty(3), np.empty(3)
    u = np.linspace(0, 1, 61)
    for _ in range(40):
        a, b, c, p, q = rng.normal(size=(5, 3))
        d = segment_triangle_distance(p, q, a, b, c, x, y)
        # sample both: points of the segment, and of the triangle (barycentric grid)
        seg = p + u[:, None] * (q - p)
        s, t = np.meshgrid(u, u)
        keep = s + t <= 1
        tri = a + s[keep][:, None] * (b - a) + t[keep][:, None] * (c - a)
        sampled = np.sqrt(((seg[:, None, :] - tri[None]) ** 2).sum(-1)).min()
        assert d <= sampled + 1e-12  # never more than any pair of points
        assert d > sampled - 0.06  # and close to the sampled minimum (grid spacing)
    # a segment through the triangle: 0; parallel above it: its height
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    assert segment_triangle_distance(
        np.array([0.2, 0.2, -1]), np.array([0.2, 0.2, 1]), a, b, c, x, y
    ) == pytest.approx(0.0, abs=1e-15)
    assert segment_triangle_distance(
        np.array([0.1, 0.1, 0.3]), np.array([0.3, 0.2, 0.3]), a, b, c, x, y
    ) == pytest.approx(0.3)
    p, q = np.array([0.0, 0, 0]), np.array([2.0, 0, 0])
    assert _segment_segment_d2(p, q, np.array([1.0, 1, 0]), np.array([1.0, 3, 0])) == 1.0


def test_the_filter_measures_bullets_own_distances(ent):
    with World(_reach(ent, 0.03)) as w:  # everything in reach: distances are all exact
        w.step(50)
        d = w.proximity.distances(_states(w))
        links = w._proximity_links  # one entry per collision shape (a link may carry several)
        for link in sorted(set(links)):
            mine = min(d[k] for k, li in enumerate(links) if li == link)
            bullet = _bullet_distance(w, link)
            shapes = pb.getCollisionShapeData(w.robot, link, physicsClientId=w.client)
            if any(sh[2] == pb.GEOM_BOX for sh in shapes):  # a box is bounded by a capsule
                assert bullet - 1e-3 < mine <= bullet + 1e-5
            else:
                assert mine == pytest.approx(bullet, abs=2e-5)  # GJK's own tolerance


def test_free_colliders_are_culled_and_near_ones_are_not(ent):
    with World(ideal(ent)) as w:
        w.step(50)
        prox = w.proximity
        assert prox is not None and not prox.on.any()  # home: 2.3 mm and more from the wall
        drive_motors(w, w.capstan_map.motors_from_sections(BEND))
        assert any(c.body == "phantom" for c in w.contacts())
        d = prox.distances(_states(w))
        assert prox.on[d < prox.reach].all()  # every collider at the wall collides
        assert not prox.on.all()  # and the rest still do not


def test_a_collider_that_stays_clear_is_not_measured_again_until_it_has_moved():
    V = np.array([[-1.0, -1, 0], [1, -1, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2]])
    f = ProximityFilter(
        V, F, np.zeros((0, 4)), np.array([0.01]), np.array([0.005]), np.zeros((1, 3)),
        np.array([[0.0, 0, 1]]), reach=0.001,
    )  # fmt: skip
    state = np.array([0.0, 0.0, 0.1, 0, 0, 0, 1.0])  # a capsule whose end is 9 cm above
    assert not f.update(state)[0]
    cap = f.known[0]
    assert cap == pytest.approx(0.001 + 2 * 0.01 + 0.0002 + 0.002)  # unknown motion: 1 cm
    first_on = None
    for z in np.arange(0.099, 0.0, -0.001):  # down, 1 mm per check
        state[2] = z
        on = f.update(state)[0]
        d = z - 0.01 - 0.005  # the true clearance
        if d < 0.001 + 2 * 0.001 + 0.0002:
            assert on  # never culled within its reach
        if z > 0.08:
            assert f.known[0] == cap  # not measured: clear by what it knew minus its motion
        if on and first_on is None:
            first_on = z
    assert first_on == pytest.approx(0.018, abs=1e-9)
    f.invalidate()  # a teleport: any motion is allowed for
    state[2] = 0.0201
    assert f.update(state)[0]  # 5.1 mm: within 1 mm + 2 × 1 cm


def _variant(ent, change, on):
    sc = _reach(ideal(ent), 0.001 if (on or change != "filter") else 0.0)
    w = World(sc)
    if change == "margin":
        assert set_broadphase_margin(BULLET_BROADPHASE_MARGIN if on else 0.0)
    return w


@pytest.mark.parametrize("change", ["filter", "margin"])
def test_in_free_space_neither_changes_the_physics_by_a_bit(ent, change):
    def run(on):
        rng = np.random.default_rng(5)
        with _variant(ent, change, on) as w:
            dev = w.backends()
            phi = dev.snake.read().position.copy()
            for _ in range(30):  # small random motions inside the lumen, off its wall
                phi = phi + rng.uniform(-1, 1, 7) * dev.snake.velocity_limit * 0.002
                dev.snake.command(phi)
                w.step(10)
            assert w.contacts() == []
            return w.ground_truth_half_joint_angles(), w.arm_state()[0]

    a, b = run(True), run(False)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


@pytest.mark.parametrize("change", ["filter", "margin"])
def test_against_the_wall_both_give_the_same_contact(ent, change):
    """Pushed hard into the wall the body's shape depends on the order the solver meets its
    contacts (friction admits many equilibria: the sections differ by up to 0.05 rad, and the
    summed normal force by up to ×2, between runs that differ only in that order); what the
    contact must do does not: the wall pushes back, is not entered, and deflects the body."""

    def run(on):
        with _variant(ent, change, on) as w:
            drive_motors(w, w.capstan_map.motors_from_sections(BEND))
            cs = w.contacts()
            return (
                sum(c.force for c in cs),
                max(c.penetration for c in cs),
                BEND[5] - w.ground_truth_section_angles()[5],
            )

    (fa, pa, da), (fb, pb_, db) = run(True), run(False)
    assert fa > 1.0 and fb > 1.0
    assert pa < 1e-3 and pb_ < 1e-3
    assert da > 0.1 and db > 0.1


def test_bullets_broadphase_margin_is_restored_in_every_world(ent):
    with World(ent):
        assert broadphase_margin() == BULLET_BROADPHASE_MARGIN
    assert set_broadphase_margin(0.0) and broadphase_margin() == 0.0
    with World(ent):  # PyBullet zeroes it again; the world sets it back
        assert broadphase_margin() == BULLET_BROADPHASE_MARGIN
