"""The mouth/oesophagus phantom: a tube mesh generated from anatomical sections.

The lumen follows a centre line that starts at the RCM point (the mouth entry) along the
insertion direction (+z of the RCM frame), bends by ``pharynx_bend`` about the RCM x axis over
the oropharynx and hypopharynx, then follows the oesophagus' curvature.  Each cross-section is
an ellipse (lateral ``width`` along x, antero-posterior ``height`` along y) whose diameters blend
smoothly between sections.  The triangles face the lumen (their normals point inwards) and the
far end is closed, so the tip camera sees tissue.  The dimensions and their sources are in
``scenes/ent.yaml``.

This module is pure numpy (it writes an OBJ file); :mod:`i2snake.sim.world` loads the OBJ as a
static concave triangle mesh.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from i2snake.config.scene import Phantom


@dataclass(frozen=True)
class PhantomGeometry:
    """The sampled centre line and the mesh, all in the RCM frame [m].

    Attributes:
        s: Arc length of each ring [m].
        centre: Centre-line points (n, 3).
        tangent, lateral, anterior: Unit frame of each ring (n, 3): along the lumen, towards the
            patient's left (the ellipse's ``width`` axis) and anterior (``height`` axis).
        half_width, half_height: Semi-axes of each ring [m].
        vertices, uv, faces: The mesh (faces index ``vertices``, counter-clockwise seen from
            inside the lumen).
    """

    s: np.ndarray
    centre: np.ndarray
    tangent: np.ndarray
    lateral: np.ndarray
    anterior: np.ndarray
    half_width: np.ndarray
    half_height: np.ndarray
    vertices: np.ndarray
    uv: np.ndarray
    faces: np.ndarray

    def frame_at(
        self, s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float]:
        """(centre, tangent, lateral, anterior, half_width, half_height) at arc length ``s``."""
        s = float(np.clip(s, self.s[0], self.s[-1]))

        def interp(a: np.ndarray) -> np.ndarray:
            return np.array([np.interp(s, self.s, a[:, k]) for k in range(a.shape[1])])

        t = interp(self.tangent)
        t /= np.linalg.norm(t)
        lat = interp(self.lateral)
        lat -= t * (lat @ t)
        lat /= np.linalg.norm(lat)
        return (
            interp(self.centre),
            t,
            lat,
            np.cross(t, lat),
            float(np.interp(s, self.s, self.half_width)),
            float(np.interp(s, self.s, self.half_height)),
        )

    def wall_point(self, s: float, angle: float) -> tuple[np.ndarray, np.ndarray]:
        """A point on the wall at arc length ``s`` and ``angle`` around the lumen (from the
        lateral axis towards the anterior one), and the inward unit normal there."""
        c, _, lat, ant, a, b = self.frame_at(s)
        p = c + a * math.cos(angle) * lat + b * math.sin(angle) * ant
        n = -(b * math.cos(angle) * lat + a * math.sin(angle) * ant)
        return p, n / np.linalg.norm(n)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


BLEND = 0.01
"""[m] The diameters blend smoothly over ±BLEND around each section boundary."""

CURVE_TOLERANCE = 0.0002
"""[m] How far the collision mesh's centre line (chords between rings) may depart from the
curved centre line, and its diameters from the smooth blends."""


def _section_bounds(ph: Phantom) -> tuple[np.ndarray, np.ndarray]:
    lengths = np.array([s.length for s in ph.sections])
    ends = np.cumsum(lengths)
    return ends - lengths, ends


def collision_rings(ph: Phantom) -> np.ndarray:
    """Arc lengths of the collision mesh's rings: dense only where the lumen changes.

    Inside the ±:data:`BLEND` zone of a section boundary the rings are ``BLEND/4`` apart (the
    smoothstep is then followed within 0.1 mm); where the centre line curves they are close
    enough that a chord of the outer wall departs from its arc by at most
    :data:`CURVE_TOLERANCE` (``h ≤ √(8·tol / (κ·(1 + r·κ)))``); along a straight lumen of constant section, where a longer
    triangle is exact, at most ``collision_ring_spacing`` apart.  Fewer triangles near the
    snake mean fewer of Bullet's capsule–triangle tests per step.
    """
    starts, ends = _section_bounds(ph)
    total = float(ends[-1])
    bend_start, bend_end = starts[1], ends[2]
    knots = {0.0, total, float(bend_start), float(bend_end), float(starts[3])}
    for b in starts[1:]:
        knots |= {float(b - BLEND), float(b + BLEND)}
    knots = np.array(sorted(k for k in knots if 0.0 <= k <= total))
    bend_kappa = abs(ph.pharynx_bend) / (bend_end - bend_start)
    r_max = 0.5 * max(max(sec.width, sec.height) for sec in ph.sections)
    out = [0.0]
    for a, b in itertools.pairwise(knots):
        if b - a <= 1e-12:
            continue
        mid = 0.5 * (a + b)
        h = ph.collision_ring_spacing
        if any(abs(mid - x) < BLEND for x in starts[1:]):
            h = min(h, BLEND / 4)
        kappa = (bend_kappa if bend_start <= mid <= bend_end else 0.0) + (
            abs(ph.oesophagus_curvature) if mid >= starts[3] else 0.0
        )
        if kappa > 0.0:  # the outer wall, r_max off the centre line, curves the most
            h = min(h, math.sqrt(8.0 * CURVE_TOLERANCE / (kappa * (1.0 + r_max * kappa))))
        n = max(1, math.ceil((b - a) / h - 1e-9))
        out.extend(np.linspace(a, b, n + 1)[1:].tolist())
    return np.array(out)


def build_geometry(ph: Phantom, s: np.ndarray | None = None) -> PhantomGeometry:
    """Sample the centre line and build the tube mesh of ``ph``: rings every
    ``ring_spacing``, or at the arc lengths ``s`` (from 0 to the phantom's length, increasing;
    see :func:`collision_rings`)."""
    secs = ph.sections
    starts, ends = _section_bounds(ph)
    total = float(ends[-1])
    if s is None:
        s = np.linspace(0.0, total, max(2, math.ceil(total / ph.ring_spacing) + 1))
    s = np.asarray(s, dtype=float)
    n_rings = len(s)

    # diameters: constant inside a section, smooth blend over ±blend around each boundary
    blend = BLEND
    width = np.full(n_rings, secs[0].width)
    height = np.full(n_rings, secs[0].height)
    for k in range(1, len(secs)):
        w = _smoothstep((s - (starts[k] - blend)) / (2 * blend))
        width = width + w * (secs[k].width - secs[k - 1].width)
        height = height + w * (secs[k].height - secs[k - 1].height)

    # curvature about the RCM x axis: the bend spread over oro- and hypopharynx
    bend_start, bend_end = starts[1], ends[2]

    def heading_at(x: np.ndarray) -> np.ndarray:
        # heading angle: the bend grows linearly over the pharynx, then the oesophagus'
        # constant curvature
        h = ph.pharynx_bend * np.clip((x - bend_start) / (bend_end - bend_start), 0.0, 1.0)
        return h + ph.oesophagus_curvature * np.maximum(0.0, x - starts[3])

    def tangent_at(x: np.ndarray) -> np.ndarray:
        # heading rotates z towards +y (anterior) about +x... positive bend = anterior
        h = heading_at(x)
        return np.stack([np.zeros(len(x)), np.sin(h), np.cos(h)], axis=1)

    tangent = tangent_at(s)
    # the centre line integrated on a 0.5 mm grid whatever the rings' spacing (so that coarse
    # rings still lie on the curve), then read at the rings
    x = np.union1d(np.linspace(0.0, total, max(2, math.ceil(total / 0.0005) + 1)), s)
    tx = tangent_at(x)
    cx = np.zeros((len(x), 3))
    cx[1:] = np.cumsum(0.5 * (tx[1:] + tx[:-1]) * np.diff(x)[:, None], axis=0)
    centre = np.stack([np.interp(s, x, cx[:, k]) for k in range(3)], axis=1)
    lateral = np.tile([1.0, 0.0, 0.0], (n_rings, 1))
    anterior = np.cross(tangent, lateral)

    m = ph.segments_around
    theta = np.linspace(0.0, 2 * math.pi, m, endpoint=False)
    a, b = width / 2, height / 2
    ring = (
        centre[:, None, :]
        + (a[:, None] * np.cos(theta)[None, :])[..., None] * lateral[:, None, :]
        + (b[:, None] * np.sin(theta)[None, :])[..., None] * anterior[:, None, :]
    )  # (n, m, 3)
    verts = ring.reshape(-1, 3)
    uv = np.stack(np.meshgrid(theta / (2 * math.pi), s / 0.05, indexing="xy"), axis=-1).reshape(
        -1, 2
    )
    faces = []
    for i in range(n_rings - 1):
        for j in range(m):
            A = i * m + j
            B = (i + 1) * m + j
            C = (i + 1) * m + (j + 1) % m
            D = i * m + (j + 1) % m
            faces.append((A, B, C))
            faces.append((A, C, D))
    # close the far end with a fan (facing back towards the mouth)
    cap = len(verts)
    verts = np.vstack([verts, centre[-1]])
    uv = np.vstack([uv, [0.5, s[-1] / 0.05]])
    last = (n_rings - 1) * m
    for j in range(m):
        faces.append((cap, last + (j + 1) % m, last + j))
    return PhantomGeometry(
        s=s,
        centre=centre,
        tangent=tangent,
        lateral=lateral,
        anterior=anterior,
        half_width=a,
        half_height=b,
        vertices=verts,
        uv=uv,
        faces=np.array(faces, dtype=np.int64),
    )


def obj_text(geom: PhantomGeometry) -> str:
    """The mesh as Wavefront OBJ text (vertices, texture coordinates, faces)."""
    lines = ["# i2snake phantom (generated; RCM frame, metres)"]
    lines += [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in geom.vertices]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in geom.uv]
    lines += [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in geom.faces]
    return "\n".join(lines) + "\n"


def write_obj(geom: PhantomGeometry, cache_dir: Path) -> Path:
    """Write the OBJ into ``cache_dir`` under a content-hashed name and return its path."""
    text = obj_text(geom)
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    cache_dir.mkdir(parents=True, exist_ok=True)
    path = cache_dir / f"phantom_{digest}.obj"
    if not path.is_file():
        tmp = path.with_suffix(".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    return path
