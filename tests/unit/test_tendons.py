"""Closed-form tendon lengths against the distances between hole points placed with the FK
frames, and the capstan map against finite differences and its inverse."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from i2snake.model.snake import SnakeModel
from i2snake.model.tendons import TendonModel


def hole_points(snake: SnakeModel, tendon, q):
    """World positions of the tendon's holes, two per crossed joint, from the vertebra frames."""
    cfg = snake.cfg
    r, e = cfg.rolling_radius, cfg.tendons.hole_depth
    fs = snake.forward(q)
    pts = []
    for k, (x, y) in zip(tendon.joints, tendon.lateral, strict=True):
        top = (cfg.base_length if k == 1 else cfg.vertebra_pitch - 2 * r) + (r - e)
        lower = fs[f"vertebra_{k - 1:02d}"] @ np.array([x, y, top, 1.0])
        upper = fs[f"vertebra_{k:02d}"] @ np.array([x, y, -(r - e), 1.0])
        pts += [lower[:3], upper[:3]]
    return np.array(pts)


@pytest.fixture(
    params=[None, 0.0035, 0.0075], ids=["holes-on-centre-line", "shallow-holes", "deep-holes"]
)
def models(request, platform):
    cfg = platform.snake
    if request.param is not None:
        cfg = dataclasses.replace(
            cfg, tendons=dataclasses.replace(cfg.tendons, hole_depth=request.param)
        )
    return SnakeModel(cfg), TendonModel(cfg)


def test_hole_depth_that_closes_the_faces_before_the_limit_is_refused(tmp_path):
    import yaml

    from i2snake.config.platform import load_platform
    from i2snake.errors import ConfigError
    from i2snake.resources import default_platform_config

    data = yaml.safe_load(default_platform_config().read_text())
    data["snake"]["tendons"]["hole_depth"] = 0.002
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"snake\.tendons\.hole_depth"):
        load_platform(p)


@pytest.mark.parametrize(
    ("changes", "words"),
    [
        (  # 0.5 m deep in 28 mm vertebrae was accepted
            {"tendons": {"hole_depth": 0.5}},
            "expected a hole depth < 0.014 m (half the vertebra pitch: the holes of a "
            "vertebra's two faces would meet), got 0.5 m",
        ),
        ({"tendons": {"hole_depth": 0.014}}, "expected a hole depth < 0.014 m (half the"),
        (  # the anchors of the distal tendons, inside the last vertebra
            {"tendons": {"hole_depth": 0.0075}, "tip_length": 0.001},
            "expected a hole depth < 0.006 m (the last vertebra's length, rolling_radius + "
            "tip_length), got 0.0075 m",
        ),
        ({"tendons": {"hole_depth": 0.0139}}, None),  # deep, but inside every vertebra
    ],
)
def test_hole_depth_beyond_the_vertebra_is_refused(tmp_path, changes, words):
    import yaml

    from i2snake.config.platform import load_platform
    from i2snake.errors import ConfigError
    from i2snake.resources import default_platform_config

    data = yaml.safe_load(default_platform_config().read_text())
    for key, value in changes.items():
        if isinstance(value, dict):
            data["snake"][key].update(value)
        else:
            data["snake"][key] = value
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump(data))
    if words is None:
        assert load_platform(p).snake.tendons.hole_depth == changes["tendons"]["hole_depth"]
        return
    with pytest.raises(ConfigError) as e:
        load_platform(p)
    assert f"snake.tendons.hole_depth: {words}" in str(e.value)


def test_26_tendons_8_per_section(platform):
    tm = TendonModel(platform.snake)
    assert tm.count == 26
    for sec in ("proximal", "middle", "distal"):
        assert sum(t.name.startswith(sec) for t in tm.tendons) == 8
    assert sum(t.kind == "roll" for t in tm.tendons) == 2


def test_closed_form_chords_equal_hole_distances(models):
    snake, tm = models
    rng = np.random.default_rng(3)
    for q in rng.uniform(snake.lower, snake.upper, size=(50, 7)):
        chords = tm.joint_chords(q)
        total = tm.length_changes(q)
        for i, t in enumerate(tm.tendons):
            if t.kind == "roll":
                continue
            p = hole_points(snake, t, q)
            across = np.linalg.norm(p[1::2] - p[0::2], axis=1)  # chords across the joints
            cols = [k - 1 for k in t.joints]
            assert np.abs(across - chords[i, cols]).max() < 1e-14
            # whole path (chords + segments inside the rigid vertebrae) changes as the closed form says
            p0 = hole_points(snake, t, np.zeros(7))
            path = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
            path0 = np.linalg.norm(np.diff(p0, axis=0), axis=1).sum()
            assert path - path0 == pytest.approx(total[i], abs=1e-14)


def test_pair_mismatch_follows_the_hole_depth(models):
    snake, tm = models
    r, e = snake.cfg.rolling_radius, snake.cfg.tendons.hole_depth
    q = np.array([0.0, 1.2, -0.7, 0.9, 0.4, -1.1, 0.6])
    theta = tm._theta(q)
    # research §2.2: per joint the pair needs 4 (r − e)(1 − cos θ/2) more cable than a capstan gives
    expect = []
    for m in range(6):
        last = 4 * (m // 2 + 1)
        expect.append(sum(4 * (r - e) * (1 - math.cos(theta[k] / 2)) for k in range(last)))
    assert tm.pair_mismatch(q) == pytest.approx(expect, abs=1e-15)
    if e == r:
        assert np.abs(tm.pair_mismatch(q)).max() < 1e-15
    else:  # e < r over-tensions, e > r slackens
        assert np.sign(tm.pair_mismatch(q)).tolist() == [np.sign(r - e)] * 6


def test_coupling_tendons_hold_only_equal_same_plane_joints(platform):
    tm = TendonModel(platform.snake)
    rng = np.random.default_rng(5)
    for q in rng.uniform(-1.3, 1.3, size=(20, 7)):
        assert np.abs(tm.coupling_error(q)).max() < 1e-15  # coupled joints: constant length
    # unequal joints (what the coupling forbids) would stretch one coupling tendon and slacken its mate
    lever = tm.lever.copy()
    theta = np.zeros(12)
    theta[0], theta[2] = 0.4, 0.1  # joints 1 and 3 (proximal, plane A) turning differently
    i = tm.names.index("proximal_A_couple1")
    dl = (tm.chord(theta, lever[i]) - tm.chord(0.0, lever[i]))[tm.crosses[i]].sum()
    assert abs(dl) > 1e-4


def test_motor_map_jacobian_and_inverse(platform):
    tm = TendonModel(platform.snake)
    rng = np.random.default_rng(11)
    for q in rng.uniform(-1.3, 1.3, size=(20, 7)):
        J = tm.motor_jacobian(q)
        h = 1e-6
        fd = np.column_stack(
            [
                (tm.motor_angles(q + h * np.eye(7)[i]) - tm.motor_angles(q - h * np.eye(7)[i]))
                / (2 * h)
                for i in range(7)
            ]
        )
        assert np.abs(J - fd).max() < 1e-7
        assert tm.section_angles(tm.motor_angles(q)) == pytest.approx(q, abs=1e-12)


def test_motor_angle_for_a_small_bend_is_lever_over_capstan(platform):
    """Two joints of the proximal section at lever d turn the capstan by ≈ 2·d·(q/2)/R."""
    tm = TendonModel(platform.snake)
    t = platform.snake.tendons
    q = np.zeros(7)
    q[1] = 1e-6
    d = t.actuation_radius * math.cos(t.section_angle_offsets[0])
    assert tm.motor_angles(q)[1] == pytest.approx(2 * d * (q[1] / 2) / t.capstan_radius, rel=1e-6)
    # distal motors must also move when only the proximal section bends (tendons cross it)
    assert abs(tm.motor_angles(q)[5]) > 0
