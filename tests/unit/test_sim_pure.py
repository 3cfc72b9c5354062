"""Pure parts of the simulator: transmission, phantom geometry, PNG, scene listing."""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from i2snake.config.platform import load_platform
from i2snake.config.scene import list_scenes, load_scene
from i2snake.sim.phantom import CURVE_TOLERANCE, build_geometry, collision_rings, obj_text
from i2snake.sim.png import png_bytes
from i2snake.sim.transmission import (
    CapstanMap,
    TendonTransmission,
    diagonal_map,
    diagonal_ratio,
    motor_limits,
)


@pytest.fixture(scope="module")
def platform():
    return load_platform()


def test_diagonal_ratio_is_radius_over_capstan(platform):
    t = platform.snake.tendons
    k = diagonal_ratio(platform.snake)
    assert k[0] == pytest.approx(t.roll_pulley_radius / t.capstan_radius)
    assert np.allclose(k[1:], t.actuation_radius / t.capstan_radius)
    m = diagonal_map(platform.snake)
    q = np.random.default_rng(0).uniform(-1, 1, 7)
    assert np.allclose(m.sections_from_motors(m.motors_from_sections(q)), q)


def test_backlash_operator(platform):
    import dataclasses

    scene = load_scene("ent")
    play = 0.001
    tr = dataclasses.replace(
        scene.transmission,
        ground_truth_backlash=(play,) * 7,
        ground_truth_compliance=(0.0,) * 7,
        ground_truth_elongation=(0.0,) * 7,
    )
    T = TendonTransmission(platform.snake, tr)
    r = platform.snake.tendons.capstan_radius
    k = diagonal_ratio(platform.snake)
    band = play / r
    phi = np.zeros(7)
    out = [T.update(phi, None, 1e-3)[1]]
    for x in np.linspace(0, 2 * band, 50):  # forward: dead for half the band, then follows
        phi[1] = x
        out.append(T.update(phi, None, 1e-3)[1])
    assert out[1] == 0.0
    assert out[-1] == pytest.approx((2 * band - band / 2) / k[1])
    q_top = out[-1]
    phi[1] = 2 * band - 0.9 * band  # reverse inside the band: no output change
    assert T.update(phi, None, 1e-3)[1] == pytest.approx(q_top)
    phi[1] = 2 * band - 1.5 * band  # past it
    assert T.update(phi, None, 1e-3)[1] == pytest.approx(q_top - 0.5 * band / k[1])


def test_compliance_stretches_under_load(platform):
    import dataclasses

    scene = load_scene("ent")
    c = 1e-5
    tr = dataclasses.replace(
        scene.transmission,
        ground_truth_backlash=(0.0,) * 7,
        ground_truth_compliance=(c,) * 7,
        tension_filter=1e-3,
    )
    T = TendonTransmission(platform.snake, tr)
    tau_q = np.array([0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    for _ in range(20):
        q = T.update(np.zeros(7), tau_q, 1e-3)
    d = platform.snake.tendons.actuation_radius
    # δq = c·τ_q / d² for the diagonal map (T = τ_q / d, stretch c·T, δq = stretch / d)
    assert q[1] == pytest.approx(-c * 0.2 / d**2, rel=1e-6)
    assert T.motor_current[1] > 0


def test_injected_coupled_map_is_used(platform):
    scene = load_scene("ent")
    A = np.eye(7) + 0.1 * np.tri(7, k=-1)
    import dataclasses

    cmap = CapstanMap(lambda q: A @ q, lambda phi: np.linalg.solve(A, phi))
    tr = dataclasses.replace(scene.transmission, ground_truth_backlash=(0.0,) * 7)
    T = TendonTransmission(platform.snake, tr, cmap)
    phi = A @ np.array([0.0, 0.1, 0.0, 0.2, 0.0, 0.0, 0.0])
    q = T.update(phi, None, 1e-3)
    assert np.allclose(
        q, [0.0, 0.1, 0.0, 0.2, 0.0, 0.0, 0.0]
    )  # the injected inverse, not the ratio
    lo, hi = motor_limits(platform.snake, cmap, -np.ones(7), np.ones(7))
    assert np.all(lo < 0) and np.all(hi > 0)
    assert hi[6] == pytest.approx(1.6)  # row 6 sums 1 + 6 × 0.1 at the all-upper corner


def test_phantom_geometry_follows_the_sections():
    ph = load_scene("ent").phantom
    g = build_geometry(ph)
    assert g.s[-1] == pytest.approx(ph.length)
    # inside the oesophagus the ring is a circle of the oesophagus' diameter
    i = int(np.searchsorted(g.s, ph.length - 0.05))
    r = np.linalg.norm(
        g.vertices[i * ph.segments_around : (i + 1) * ph.segments_around] - g.centre[i], axis=1
    )
    assert np.allclose(r, ph.oesophagus.width / 2, rtol=1e-6)
    # in the oral cavity: the width and the height of the open mouth
    assert g.half_width[0] == pytest.approx(ph.oral_cavity.width / 2)
    assert g.half_height[0] == pytest.approx(ph.oral_cavity.height / 2)
    # every triangle faces the lumen: its normal points towards the centre line
    v = g.vertices
    for f in g.faces[: 2 * ph.segments_around * 5]:
        a, b, c = v[f]
        n = np.cross(b - a, c - a)
        ring = int(f[0]) // ph.segments_around
        assert n @ (g.centre[ring] - a) > 0
    assert obj_text(g).count("\nf ") == len(g.faces)


def test_phantom_bend_turns_the_centre_line():
    import dataclasses

    ph = dataclasses.replace(load_scene("ent").phantom, pharynx_bend=math.radians(30))
    g = build_geometry(ph)
    t_end = g.tangent[-1]
    assert math.degrees(math.atan2(t_end[1], t_end[2])) == pytest.approx(30.0, abs=0.5)
    p, n = g.wall_point(0.3, math.pi / 2)
    c, _, _, _, _, b = g.frame_at(0.3)
    assert np.linalg.norm(p - c) == pytest.approx(b)
    assert n @ (c - p) > 0


@pytest.mark.parametrize(
    "changes",
    [{}, {"pharynx_bend": math.radians(35), "oesophagus_curvature": 4.0}],
    ids=["straight", "bent"],
)
def test_collision_rings_follow_the_lumen_within_tolerance(changes):
    import dataclasses

    ph = dataclasses.replace(load_scene("ent").phantom, **changes)
    s = collision_rings(ph)
    assert s[0] == 0.0 and s[-1] == pytest.approx(ph.length)
    assert np.all(np.diff(s) > 0) and np.diff(s).max() <= ph.collision_ring_spacing + 1e-12
    coarse = build_geometry(ph, s)
    # the reference: the same rings around, every 0.5 mm along the lumen
    fine = build_geometry(dataclasses.replace(ph, ring_spacing=0.0005))
    m = ph.segments_around
    ring = lambda g, i: g.vertices[i * m : (i + 1) * m]  # noqa: E731
    worst = 0.0
    for i, si in enumerate(fine.s):
        k = min(int(np.searchsorted(s, si, side="right")) - 1, len(s) - 2)
        t = (si - s[k]) / (s[k + 1] - s[k])
        between = (1 - t) * ring(coarse, k) + t * ring(coarse, k + 1)  # the flat triangles
        worst = max(worst, np.linalg.norm(between - ring(fine, i), axis=1).max())
    assert worst <= 1.25 * CURVE_TOLERANCE
    # straight and of constant section, a long triangle is exact: few rings there
    if not changes:
        assert len(s) < 0.5 * ph.length / 0.005


def test_png_encodes_the_pixels():
    rgb = np.random.default_rng(1).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    data = png_bytes(rgb)
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    idat = data.index(b"IDAT")
    length = int.from_bytes(data[idat - 4 : idat], "big")
    raw = zlib.decompress(data[idat + 4 : idat + 4 + length])
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(5, 1 + 7 * 3)
    assert np.all(rows[:, 0] == 0)
    assert np.array_equal(rows[:, 1:].reshape(5, 7, 3), rgb)


def test_scene_list_knows_kinds(tmp_path):
    (tmp_path / "a.yaml").write_text("kind: simulator\n")
    (tmp_path / "b.yaml").write_text("kind: scenario\n")
    (tmp_path / "c.yaml").write_text("placement: {}\n")
    assert list_scenes(tmp_path) == ["a"]
    assert "ent" in list_scenes()


def test_scene_module_is_pure():
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['pybullet'] = None; import i2snake.config.scene, "
        "i2snake.sim.phantom, i2snake.sim.transmission, i2snake.sim.png; print('ok')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "ok"
