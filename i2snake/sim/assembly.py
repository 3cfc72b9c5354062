"""The mounted platform as one URDF for PyBullet: iiwa → mount → snake → two instruments.

The arm and mount come from :class:`~i2snake.model.iiwa.ArmModel` (its iiwa meshes are
``meshes/link_N.obj`` relative to ``assets/iiwa14``; they are rewritten to absolute paths and
checked), the snake from :class:`~i2snake.model.snake.SnakeModel` (attached at the
``snake_mount`` link, frame ``snake_base``), and one instrument per instrument channel from
:func:`instrument_chain` (the one place to swap in the instrument kinematics model).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from i2snake.config.platform import Channel, Instrument, Platform
from i2snake.errors import ConfigError
from i2snake.model.chain import (
    Joint,
    Link,
    Shape,
    cylinder_inertia,
    homogeneous,
    matrix_to_rpy,
    rpy_matrix,
)
from i2snake.model.iiwa import ArmModel
from i2snake.model.snake import SnakeModel

INSTRUMENT_JOINTS = ("hinge_1", "hinge_2", "hinge_3", "hinge_4", "hinge_5", "grasper")
"""Actuated joints of one instrument, in command order (suffixes of ``<instrument>_…``)."""


def cache_dir() -> Path:
    """Where generated URDF and OBJ files go (``I2SNAKE_CACHE`` or the temp directory)."""
    root = os.environ.get("I2SNAKE_CACHE")
    path = Path(root) if root else Path(tempfile.gettempdir()) / f"i2snake-cache-{os.getuid()}"
    path.mkdir(parents=True, exist_ok=True)
    return path


def instrument_chain(
    cfg: Instrument, channel: Channel, parent: str, prefix: str
) -> tuple[list[Link], list[Joint]]:
    """One instrument: a straight deployed shaft from the channel exit, ``cfg.hinges``
    alternating orthogonal hinges, and a one-jaw grasper against a fixed jaw.

    Joints ``<prefix>hinge_1 … hinge_5`` and ``<prefix>grasper``; link ``<prefix>tip``.
    """
    r = cfg.diameter / 2
    m = 0.0005  # [kg] per link (steel, 3.8 mm × 4 mm ≈ 0.35 g)
    colour = (0.35, 0.35, 0.38, 1.0)
    links: list[Link] = []
    joints: list[Joint] = []
    shaft_len = max(cfg.deployed_length, 1e-3)
    links.append(
        Link(
            f"{prefix}shaft",
            mass=m,
            com=(0, 0, shaft_len / 2),
            inertia=cylinder_inertia(m, r, shaft_len),
            visuals=(Shape("cylinder", (r, shaft_len), xyz=(0, 0, shaft_len / 2), rgba=colour),),
            collisions=(Shape("cylinder", (r, shaft_len), xyz=(0, 0, shaft_len / 2)),),
        )
    )
    joints.append(Joint(f"{prefix}shaft_joint", "fixed", parent, f"{prefix}shaft"))
    prev, z = f"{prefix}shaft", shaft_len
    lo, hi = cfg.hinge_limits
    L = cfg.hinge_spacing
    for i in range(1, cfg.hinges + 1):
        name = f"{prefix}link_{i}"
        links.append(
            Link(
                name,
                mass=m,
                com=(0, 0, L / 2),
                inertia=cylinder_inertia(m, r, L),
                visuals=(Shape("cylinder", (r, L * 0.9), xyz=(0, 0, L / 2), rgba=colour),),
                collisions=(Shape("cylinder", (r * 0.95, L * 0.8), xyz=(0, 0, L / 2)),),
            )
        )
        axis = (1.0, 0.0, 0.0) if i % 2 == 1 else (0.0, 1.0, 0.0)
        joints.append(
            Joint(
                f"{prefix}hinge_{i}",
                "revolute",
                prev,
                name,
                xyz=(0, 0, z),
                axis=axis,
                lower=lo,
                upper=hi,
                velocity=cfg.velocity_limit,
                effort=0.05,
            )
        )
        prev, z = name, L
    jaw = cfg.jaw_length
    jaw_colour = (0.8, 0.8, 0.82, 1.0)
    for side, sign in (("fixed_jaw", -1.0), ("jaw", 1.0)):
        links.append(
            Link(
                f"{prefix}{side}",
                mass=m / 2,
                com=(0, 0, jaw / 2),
                inertia=cylinder_inertia(m / 2, r / 2, jaw),
                visuals=(
                    Shape("box", (r, r / 2, jaw), xyz=(0, sign * r / 4, jaw / 2), rgba=jaw_colour),
                ),
                collisions=(Shape("box", (r, r / 2, jaw), xyz=(0, sign * r / 4, jaw / 2)),),
            )
        )
    glo, ghi = cfg.grasper_limits
    joints.append(
        Joint(f"{prefix}fixed_jaw_joint", "fixed", prev, f"{prefix}fixed_jaw", xyz=(0, 0, z))
    )
    joints.append(
        Joint(
            f"{prefix}grasper",
            "revolute",
            prev,
            f"{prefix}jaw",
            xyz=(0, 0, z),
            axis=(-1.0, 0.0, 0.0),
            lower=glo,
            upper=ghi,
            velocity=cfg.velocity_limit,
            effort=0.05,
        )
    )
    links.append(Link(f"{prefix}tip"))
    joints.append(
        Joint(f"{prefix}tip_joint", "fixed", f"{prefix}fixed_jaw", f"{prefix}tip", xyz=(0, 0, jaw))
    )
    return links, joints


def instrument_names(platform: Platform) -> list[str]:
    """Names of the simulated instruments: ``instrument_left``, ``instrument_right`` (the
    instrument channels, at most ``instrument.count``)."""
    chans = platform.snake.channel("instrument")[: platform.instrument.count]
    return [c.name for c in chans]


def _sim_mass_split(
    links: tuple[Link, ...], platform: Platform, inertia_scale: float = 1.0
) -> list[Link]:
    """Split each vertebra's mass with the massless link between its two half joints, and
    scale the snake links' rotational inertia by ``inertia_scale``.

    The kinematic model puts 1e-6 kg between the two half joints of a rolling joint; two
    position motors in series around such a link make PyBullet's iterative solver drift
    (one half joint holds, its partner wanders).  The simulator gives that link half of the
    following vertebra's mass (the total stays the same) and a matching inertia.

    ``inertia_scale`` (the scene's ``physics.snake_inertia_scale``) is numerical
    regularisation, not anatomy or hardware: see :class:`~i2snake.config.scene.Physics`.
    Masses and centres of mass are unchanged, so gravity loads and statics are exact.
    """
    cfg = platform.snake
    m_half = cfg.vertebra_mass / 2
    r = cfg.outer_diameter / 2
    k = float(inertia_scale)
    out = []
    for link in links:
        if link.name.startswith("snake_rj"):
            inertia = cylinder_inertia(m_half, r, 2 * cfg.rolling_radius)
            out.append(
                dataclasses.replace(
                    link, mass=m_half, com=(0.0, 0.0, 0.0), inertia=tuple(i * k for i in inertia)
                )
            )
        elif link.name.startswith("snake_vertebra_"):
            scale = (m_half / link.mass if link.name != "snake_vertebra_00" else 1.0) * k
            mass = m_half if link.name != "snake_vertebra_00" else link.mass
            out.append(
                dataclasses.replace(link, mass=mass, inertia=tuple(i * scale for i in link.inertia))
            )
        else:
            out.append(link)
    return out


def platform_urdf(
    platform: Platform, snake_inertia_scale: float = 1.0, instrument_inertia_scale: float = 1.0
) -> str:
    """The whole mounted platform as one URDF document (mesh paths absolute, checked);
    ``snake_inertia_scale`` and ``instrument_inertia_scale`` multiply the rotational inertia
    of the snake's and the instruments' links (see :func:`_sim_mass_split`)."""
    arm = ArmModel(platform)
    snake = SnakeModel(platform.snake)
    arm_text = arm.urdf
    mesh_root = platform.arm.urdf_path.parent
    source = str(platform.arm.urdf_path)

    def absolute(mt: re.Match) -> str:
        name = mt.group(1)
        p = Path(name) if os.path.isabs(name) else mesh_root / name
        if not p.is_file():
            raise ConfigError(source, "mesh", f"file not found: {p}")
        return f'filename="{p}"'

    arm_text = re.sub(r'filename="([^"]+)"', absolute, arm_text)
    body = arm_text[arm_text.index(">", arm_text.index("<robot")) + 1 : arm_text.rindex("</robot>")]
    parts = [body]
    parts += [
        link.xml() for link in _sim_mass_split(snake.chain.links, platform, snake_inertia_scale)
    ]
    parts += [j.xml() for j in snake.chain.joints]
    parts.append(Joint("snake_base_joint", "fixed", "snake_mount", snake.chain.links[0].name).xml())
    for ch in platform.snake.channel("instrument")[: platform.instrument.count]:
        links, joints = instrument_chain(
            platform.instrument, ch, f"snake_channel_{ch.name}", f"{ch.name}_"
        )
        parts += [
            dataclasses.replace(
                link, inertia=tuple(i * instrument_inertia_scale for i in link.inertia)
            ).xml()
            for link in links
        ]
        parts += [j.xml() for j in joints]
    text = _capsules("\n".join(parts))
    # only the snake and the instruments touch anything (the phantom): the arm's and the
    # mount's collision shapes would only cost the broadphase an update per link per step
    touching = ("snake_", *(f"{ch.name}_" for ch in platform.snake.channel("instrument")))
    text = re.sub(
        r'(<link name="([^"]+)"[^>]*>)(.*?)(</link>)',
        lambda mt: (
            mt.group(0)
            if mt.group(2).startswith(touching)
            else mt.group(1)
            + re.sub(r"<collision>.*?</collision>", "", mt.group(3), flags=re.S)
            + mt.group(4)
        ),
        text,
        flags=re.S,
    )
    text = re.sub(r'(<link name="[^"]+")\s*/>', r"\1></link>", text)
    text = re.sub(
        r'(<link name="[^"]+">)((?:(?!</link>).)*?</link>)', _add_inertial, text, flags=re.S
    )
    return (
        '<?xml version="1.0"?>\n<!-- generated by i2snake.sim.assembly; do not edit -->\n'
        '<robot name="i2snake_platform">\n' + text + "\n</robot>\n"
    )


_CYLINDER_COLLISION = re.compile(
    r'<collision><origin xyz="([^"]*)" rpy="([^"]*)"/>'
    r'<geometry><cylinder radius="([^"]*)" length="([^"]*)"/>'
)


def _capsules(text: str) -> str:
    """Collision cylinders become capsules of the same radius and overall length.

    Bullet's cylinder–triangle contact is about twice as slow as capsule–triangle against
    the phantom mesh; a vertebra's ends are rolling surfaces, so rounded ends are also
    the better shape.  (Visual shapes and the kinematic model keep their cylinders.)
    """

    def cap(m: re.Match) -> str:
        r, length = float(m.group(3)), float(m.group(4))
        core = max(1e-5, length - 2 * r)
        return (
            f'<collision><origin xyz="{m.group(1)}" rpy="{m.group(2)}"/>'
            f'<geometry><capsule radius="{r!r}" length="{core!r}"/>'
        )

    return _CYLINDER_COLLISION.sub(cap, text)


_TINY_INERTIAL = (
    '<inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1e-05"/>'
    '<inertia ixx="1e-11" ixy="0" ixz="0" iyy="1e-11" iyz="0" izz="1e-11"/></inertial>'
)


def _add_inertial(mt: re.Match) -> str:
    """Frame-only links get a negligible mass: PyBullet would give them 1 kg otherwise."""
    head, rest = mt.group(1), mt.group(2)
    if "<inertial" in rest:
        return head + rest
    return head + _TINY_INERTIAL + rest


def without_joint_stops(text: str) -> str:
    """The URDF without its joints' position limits (``lower``/``upper`` of every ``<limit>``;
    effort and velocity stay).

    PyBullet turns each limited joint into a joint-limit constraint that the solver visits on
    every step, at or away from the limit: for the platform's 44 joints that is about 13 µs
    of a 60 µs step (Bullet's own profile).  The world loads this variant and adds a joint's
    stop only when the joint first reaches it (:meth:`~i2snake.sim.world.World.step`).
    """
    return re.sub(
        r"<limit\b[^>]*>",
        lambda mt: re.sub(r'\s(?:lower|upper)="[^"]*"', "", mt.group(0)),
        text,
    )


FRAME_MASS = 1e-5
"""A link on a fixed joint with no geometry and at most this mass [kg] is a named frame
(``snake_tip``, ``snake_camera``, a channel exit …), not a body."""


def _origin(el: ET.Element) -> np.ndarray:
    o = el.find("origin")
    if o is None:
        return np.eye(4)
    xyz = [float(x) for x in o.get("xyz", "0 0 0").split()]
    rpy = [float(x) for x in o.get("rpy", "0 0 0").split()]
    return homogeneous(rpy_matrix(rpy), xyz)


def _set_origin(el: ET.Element, T: np.ndarray) -> None:
    o = el.find("origin")
    if o is None:
        o = ET.SubElement(el, "origin")
    o.set("xyz", " ".join(repr(float(x)) for x in T[:3, 3]))
    o.set("rpy", " ".join(repr(float(x)) for x in matrix_to_rpy(T[:3, :3])))


def _is_frame(link: ET.Element) -> bool:
    if link.find("collision") is not None or link.find("visual") is not None:
        return False
    mass = link.find("inertial/mass")
    return mass is None or float(mass.get("value", "0")) <= FRAME_MASS


def fold_frame_links(text: str) -> tuple[str, dict[str, tuple[str, np.ndarray]]]:
    """The URDF with its named frames folded into the bodies that carry them.

    Each link that is only a frame (:data:`FRAME_MASS`: fixed joint, no geometry, no mass to
    speak of) is removed; the joints it parented are re-attached to its parent with the
    composed origin.  Bullet runs its articulated-body algorithm twice a step over every link,
    fixed or not: the platform's 61 links cost 53–69 µs a step, its 50 bodies without the 11
    frames 37–43 µs (stepping alone, this machine).  The frames' 1e-6 kg are dropped; use
    :func:`massless_frames` on the text given to a model that must match (the servo's).

    Returns:
        The folded URDF, and frame name → (the link now carrying it, 4×4 pose of the frame in
        that link's frame).
    """
    root = ET.fromstring(text)
    links = {el.get("name"): el for el in root.findall("link")}
    frames: dict[str, tuple[str, np.ndarray]] = {}
    for j in list(root.findall("joint")):
        child = j.find("child").get("link")
        if j.get("type") != "fixed" or not _is_frame(links[child]):
            continue
        parent, T = j.find("parent").get("link"), _origin(j)
        for k in root.findall("joint"):
            if k.find("parent").get("link") == child:
                k.find("parent").set("link", parent)
                _set_origin(k, T @ _origin(k))
        for name, (carrier, T_c) in frames.items():
            if carrier == child:
                frames[name] = (parent, T @ T_c)
        frames[child] = (parent, T)
        root.remove(j)
        root.remove(links[child])
    return ET.tostring(root, encoding="unicode"), frames


def massless_frames(text: str, names: set[str] | list[str]) -> str:
    """The URDF with the ``<inertial>`` of the named links removed (the frames
    :func:`fold_frame_links` folds: a model of the unfolded URDF then weighs what Bullet's
    body weighs)."""
    root = ET.fromstring(text)
    wanted = set(names)
    for link in root.findall("link"):
        if link.get("name") in wanted:
            for el in link.findall("inertial"):
                link.remove(el)
    return ET.tostring(root, encoding="unicode")


def write_urdf(text: str, stem: str = "platform") -> Path:
    """Write a URDF text into the cache directory under a content-hashed name."""
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    path = cache_dir() / f"{stem}_{digest}.urdf"
    if not path.is_file():
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    return path


def write_platform_urdf(
    platform: Platform,
    joint_stops: bool = True,
    snake_inertia_scale: float = 1.0,
    instrument_inertia_scale: float = 1.0,
) -> Path:
    """Write :func:`platform_urdf` into the cache directory (content-hashed name);
    ``joint_stops=False``: the variant of :func:`without_joint_stops`."""
    text = platform_urdf(platform, snake_inertia_scale, instrument_inertia_scale)
    if not joint_stops:
        text = without_joint_stops(text)
    return write_urdf(text)
