"""Rendering: the tip camera with its light, and room views.

The tip camera sits on the ``snake_camera`` link (OpenCV convention: z along the view, x to the
image's right, y down).  PyBullet renders with its TinyRenderer (works headless in DIRECT)
lit from the camera's own direction; the light's falloff is then applied from the depth
buffer: a source on the camera axis gives an irradiance ∝ 1/d², so each pixel is scaled by
``gain · (d_ref / d)²`` (capped at 1) plus a small ambient term.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from i2snake.config.platform import Camera as CameraConfig
from i2snake.config.scene import CameraSettings
from i2snake.sim._pybullet import pb

if TYPE_CHECKING:
    from i2snake.sim.world import World


def linear_depth(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """Metric depth along the optical axis [m] from PyBullet's non-linear depth buffer."""
    return far * near / (far - (far - near) * buffer)


def render_view(
    client: int,
    eye: np.ndarray,
    target: np.ndarray,
    up: np.ndarray,
    fov_y: float,
    width: int,
    height: int,
    near: float,
    far: float,
    light_direction: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 1.0),
) -> tuple[np.ndarray, np.ndarray]:
    """Render one view: (rgb uint8 H×W×3, metric depth H×W [m])."""
    cam = (client, eye, target, up, fov_y, width, height, near, far, light_direction)
    rgb, depth, _ = render_layers(*cam, mask=False)
    return rgb, depth


def render_layers(
    client: int,
    eye: np.ndarray,
    target: np.ndarray,
    up: np.ndarray,
    fov_y: float,
    width: int,
    height: int,
    near: float,
    far: float,
    light_direction: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 1.0),
    mask: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`render_view` with the segmentation mask: (rgb, depth [m], body id H×W, −1
    where no body is; ``None`` without ``mask``, which renders faster)."""
    view, proj = view_projection(client, eye, target, up, fov_y, width, height, near, far)
    _, _, rgba, depth, seg = pb.getCameraImage(
        width,
        height,
        view,
        proj,
        lightDirection=list(light_direction),
        shadow=0,
        lightAmbientCoeff=0.35,
        lightDiffuseCoeff=0.75,
        lightSpecularCoeff=0.1,
        renderer=pb.ER_TINY_RENDERER,
        flags=0 if mask else pb.ER_NO_SEGMENTATION_MASK,
        physicsClientId=client,
    )
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)
    depth = linear_depth(np.asarray(depth, dtype=np.float64).reshape(height, width), near, far)
    ids = np.asarray(seg, dtype=np.int64).reshape(height, width) if mask else None
    return np.ascontiguousarray(rgba[:, :, :3]), depth, ids


def view_projection(
    client: int,
    eye: np.ndarray,
    target: np.ndarray,
    up: np.ndarray,
    fov_y: float,
    width: int,
    height: int,
    near: float,
    far: float,
) -> tuple[list[float], list[float]]:
    """PyBullet's view and projection matrices (column-major 16) of a camera."""
    view = pb.computeViewMatrix(
        np.asarray(eye, dtype=float).tolist(),
        np.asarray(target, dtype=float).tolist(),
        np.asarray(up, dtype=float).tolist(),
        physicsClientId=client,
    )
    proj = pb.computeProjectionMatrixFOV(
        math.degrees(fov_y), width / height, near, far, physicsClientId=client
    )
    return list(view), list(proj)


def project_points(
    points: np.ndarray, view: list[float], proj: list[float], width: int, height: int
) -> np.ndarray:
    """Pixel coordinates (n×2: column, row from the top-left corner, pixel centres at
    +0.5) of world points (n×3) in the image that ``view``/``proj`` render; NaN for a point
    behind the camera."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    V = np.array(view, dtype=float).reshape(4, 4).T  # column-major → row-major
    P = np.array(proj, dtype=float).reshape(4, 4).T
    clip = (P @ V @ np.hstack([p, np.ones((len(p), 1))]).T).T
    w = clip[:, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        ndc = clip[:, :2] / w[:, None]
    px = np.column_stack([(ndc[:, 0] + 1.0) * 0.5 * width, (1.0 - ndc[:, 1]) * 0.5 * height])
    px[w <= 0] = np.nan
    return px


def apply_light(
    rgb: np.ndarray,
    depth: np.ndarray,
    fov_y: float,
    reference_distance: float,
    ambient: float,
    gain: float,
    far: float,
) -> np.ndarray:
    """Scale ``rgb`` by the light on the camera axis: ``gain·(d_ref/d)²`` (≤ 1) + ambient,
    ``d`` the distance along each pixel's ray [m]; beyond the far plane it is dark."""
    h, w = depth.shape
    f = 0.5 * h / math.tan(0.5 * fov_y)
    u = (np.arange(w) - 0.5 * (w - 1)) / f
    v = (np.arange(h) - 0.5 * (h - 1)) / f
    ray = np.sqrt(1.0 + u[None, :] ** 2 + v[:, None] ** 2)
    d = np.maximum(depth * ray, 1e-6)
    light = np.minimum(1.0, gain * (reference_distance / d) ** 2) + ambient
    light = np.where(depth >= far * 0.999, ambient, np.minimum(light, 1.0))
    return np.clip(rgb * light[..., None], 0, 255).astype(np.uint8)


class TipCamera:
    """The snake's tip camera and light, rendered from a :class:`World`."""

    def __init__(self, world: World, cfg: CameraConfig, settings: CameraSettings) -> None:
        self.world = world
        self.cfg = cfg
        self.settings = settings
        self.width, self.height = cfg.width, cfg.height
        self.latest: tuple[float, np.ndarray, np.ndarray] | None = None
        self.frames = 0
        self._room_shown = True
        self._room_rgba: dict[int, tuple[float, ...]] | None = None

    def pose(self) -> np.ndarray:
        """``T_world_camera`` (OpenCV axes) [4×4]."""
        return self.world.link_frame("snake_camera").T

    def room_out_of_sight(self, eye: np.ndarray) -> bool:
        """True when nothing outside the phantom can be in the picture: the camera is inside
        the lumen (a tube closed at its far end) and the mouth, its only opening, is farther
        than the far clip plane.  Then the room (floor, table, head) need not be rendered:
        the frame is the same without it (nor the arm, see :meth:`show_room`), and the
        renderer is about a third faster."""
        g = self.world.phantom_geometry
        if g is None or not self.world.room_bodies:
            return False
        T = self.world.T_world_rcm
        p = T[:3, :3].T @ (np.asarray(eye, dtype=float) - T[:3, 3])
        if np.linalg.norm(p - g.centre[0]) - max(g.half_width[0], g.half_height[0]) <= self.cfg.far:
            return False
        i = int(np.argmin(np.linalg.norm(g.centre - p, axis=1)))
        d = p - g.centre[i]
        u, v = d @ g.lateral[i] / g.half_width[i], d @ g.anterior[i] / g.half_height[i]
        return u * u + v * v < 0.8**2

    def show_room(self, show: bool) -> None:
        """Draw the room's bodies and the arm (or leave them out of the renders: alpha 0).

        The arm, its flange, the F/T sensor, the handle and the snake mount are outside the
        mouth too (the snake passes through the RCM at the mouth), so whenever the room cannot
        be seen neither can they: about 14 000 of the scene's triangles.
        """
        if show == self._room_shown:
            return
        c = self.world.client
        for (body, link, shape), rgba in self._room_colours().items():
            colour = rgba if show else (*rgba[:3], 0.0)  # alpha 0: the renderer skips it
            pb.changeVisualShape(
                body, link, shapeIndex=shape, rgbaColor=list(colour), physicsClientId=c
            )
        self._room_shown = show

    def _room_colours(self) -> dict[tuple[int, int, int], tuple[float, ...]]:
        """The colour of every visual shape that is outside the mouth, keyed by (body, link,
        shape index)."""
        if self._room_rgba is None:
            w, c = self.world, self.world.client
            self._room_rgba = {
                (b, -1, -1): tuple(pb.getVisualShapeData(b, physicsClientId=c)[0][7])
                for b in w.room_bodies.values()
            }
            outside = set(w.links_outside_mouth())
            per_link: dict[int, int] = {}
            for vs in pb.getVisualShapeData(w.robot, physicsClientId=c):
                link = vs[1]
                if link in outside:
                    k = per_link.get(link, 0)
                    per_link[link] = k + 1
                    self._room_rgba[(w.robot, link, k)] = tuple(vs[7])
        return self._room_rgba

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """Render now: (rgb with the light applied, metric depth [m])."""
        T = self.pose()
        eye, z, y = T[:3, 3], T[:3, 2], T[:3, 1]
        c = self.cfg
        k = self.settings.render_scale
        w, h = max(1, round(c.width * k)), max(1, round(c.height * k))
        # (headless only: in the GUI the room would flicker in the overview)
        self.show_room(self.world.gui or not self.room_out_of_sight(eye))
        rgb, depth = render_view(
            self.world.client, eye, eye + z, -y, c.fov_y, w, h, c.near, c.far, light_direction=-z
        )
        lt = self.settings.light
        rgb = apply_light(rgb, depth, c.fov_y, lt.reference_distance, lt.ambient, lt.gain, c.far)
        if (w, h) != (c.width, c.height):
            rows = (np.arange(c.height) * h) // c.height
            cols = (np.arange(c.width) * w) // c.width
            # (take: 2 ms for both images where fancy indexing took 7.5 ms)
            rgb = rgb.take(rows, axis=0).take(cols, axis=1)
            depth = depth.take(rows, axis=0).take(cols, axis=1)
        return np.ascontiguousarray(rgb), np.ascontiguousarray(depth)

    def capture(self) -> None:
        """Render and keep the frame as the newest (stamped with the world's time)."""
        rgb, depth = self.render()
        self.latest = (self.world.t, rgb, depth)
        self.frames += 1
