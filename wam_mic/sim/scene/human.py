"""The human (visual only): example-robot-data's model as mocap bodies, posed from the hand."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import mujoco
import numpy as np
from dm_control import mjcf

from wam_mic.errors import InputError


def human_description_dir() -> Path:
    """Folder of example-robot-data's ``human_description`` (its URDF and STL meshes).

    Found through the installed files of the distribution ``example-robot-data`` (a cmeel
    package, so ``import example_robot_data`` need not work). The human model is BSD-2-Clause,
    "original work by Gepetto Team members" (its README.md).

    Raises:
        FileNotFoundError: the distribution is not installed or lacks ``human.urdf``.
    """
    try:
        files = metadata.distribution("example-robot-data").files or []
    except metadata.PackageNotFoundError:
        raise FileNotFoundError("the distribution example-robot-data is not installed") from None
    for file in files:
        if file.as_posix().endswith("human_description/robots/human.urdf"):
            return Path(file.locate()).resolve().parents[1]
    raise FileNotFoundError("example-robot-data has no human_description/robots/human.urdf")


# In the URDF's zero pose the human stands with the arms hanging; its frames follow the ISB
# convention (x anterior, y superior, z to the right).

R_WORLD_HUMAN = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
"""Rotation world <- ISB for a human facing -x1: anterior -x1, superior +z, right +x2."""
GRIP = 0.07
"""Wrist-to-grip distance [m] along the hand (the palm's centre, ~40 % of the hand mesh)."""
_MEDIAL = 0.06
"""How far [m] the hand is carried inside (towards the midline of) the right shoulder."""
_MAX_LEAN = 1.0
"""Largest forward lean [rad] of the upper body."""

_LEGS = (
    "middle_pelvis",
    "left_upperleg",
    "left_lowerleg",
    "left_foot",
    "right_upperleg",
    "right_lowerleg",
    "right_foot",
)
_TORSO = (
    "middle_abdomen",
    "middle_thorax",
    "middle_head",
    "left_upperarm",
    "left_lowerarm",
    "left_hand",
)
_MATERIALS = {
    "middle_pelvis": "trousers",
    "left_upperleg": "trousers",
    "left_lowerleg": "trousers",
    "right_upperleg": "trousers",
    "right_lowerleg": "trousers",
    "left_foot": "shoe",
    "right_foot": "shoe",
    "middle_head": "skin",
    "left_hand": "skin",
}


@dataclass(frozen=True)
class _Visual:
    mesh: str
    """File name of the STL in ``meshes/``."""
    scale: tuple[float, float, float]
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]


@dataclass(frozen=True)
class _Link:
    parent: str | None
    xyz: np.ndarray
    """shape (3,), [m]: origin of the joint to the parent, in the parent's frame."""
    visuals: tuple[_Visual, ...]


def _floats(text: str | None, default: str = "0 0 0") -> tuple[float, ...]:
    return tuple(float(v) for v in (text or default).split())


def read_urdf(path: Path) -> dict[str, _Link]:
    """Links of a URDF: parent, joint origin and mesh visuals (all of its rpy must be zero)."""
    robot = ET.parse(path).getroot()
    parents: dict[str, tuple[str, np.ndarray]] = {}
    for joint in robot.iter("joint"):
        origin = joint.find("origin")
        attrs = origin.attrib if origin is not None else {}
        if any(abs(v) > 1e-12 for v in _floats(attrs.get("rpy"))):
            raise InputError(f"{path.name}: joint {joint.get('name')} has a rotated origin")
        child = joint.find("child").get("link")
        parents[child] = (joint.find("parent").get("link"), np.array(_floats(attrs.get("xyz"))))
    links = {}
    for link in robot.iter("link"):
        visuals = []
        for visual in link.iter("visual"):
            mesh = visual.find("geometry/mesh")
            if mesh is None:
                continue
            origin = visual.find("origin")
            attrs = origin.attrib if origin is not None else {}
            visuals.append(
                _Visual(
                    mesh=Path(mesh.get("filename")).name,
                    scale=_floats(mesh.get("scale"), "1 1 1"),
                    xyz=_floats(attrs.get("xyz")),
                    rpy=_floats(attrs.get("rpy")),
                )
            )
        parent, xyz = parents.get(link.get("name"), (None, np.zeros(3)))
        links[link.get("name")] = _Link(parent, xyz, tuple(visuals))
    return links


def _zero_pose(links: dict[str, _Link], name: str) -> np.ndarray:
    """Origin of link ``name`` in the root link's frame in the zero pose, shape (3,) [m]."""
    link = links[name]
    return link.xyz if link.parent is None else _zero_pose(links, link.parent) + link.xyz


def _read_stl_vertices(path: Path) -> np.ndarray:
    """Vertices of a binary STL file, shape (3 * n_triangles, 3), in the file's units."""
    raw = path.read_bytes()
    count = int(np.frombuffer(raw, dtype="<u4", count=1, offset=80)[0])
    if len(raw) != 84 + 50 * count:
        raise InputError(f"{path.name}: not a binary STL file")
    record = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    return np.frombuffer(raw, dtype=record, count=count, offset=84)["v"].reshape(-1, 3)


def add_mesh_geoms(
    root: mjcf.RootElement,
    body: mjcf.Element,
    visuals: tuple[_Visual, ...],
    offset,
    material,
    human_dir: Path,
) -> None:
    """Add ``visuals`` to ``body`` as visual-only mesh geoms, displaced by ``offset`` [m]."""
    for visual in visuals:
        name = f"{Path(visual.mesh).stem}_{'_'.join(f'{s:g}' for s in visual.scale)}"
        mesh = root.asset.find("mesh", name)
        if mesh is None:
            mesh = root.asset.add(
                "mesh",
                name=name,
                file=str(human_dir / "meshes" / visual.mesh),
                scale=list(visual.scale),
            )
        body.add(
            "geom",
            type="mesh",
            mesh=mesh,
            material=material,
            contype=0,
            conaffinity=0,
            group=1,
            mass=0.0,
            pos=np.add(visual.xyz, offset),
            euler=list(visual.rpy),
        )


@dataclass(frozen=True)
class RigSpec:
    """The human's geometry in its ISB frame [m], and the names of its mocap bodies."""

    pelvis_height: float
    shoulder: np.ndarray
    """shape (3,): right shoulder (upper arm origin) relative to the lumbar joint (= pelvis)."""
    upper_arm: float
    forearm: float


def add_human(root: mjcf.RootElement, human_dir: Path) -> RigSpec:
    """The posed human body, as four visual-only mocap bodies; returns its geometry.

    The body is example-robot-data's ``human_description`` (BSD-2-Clause, "original work by
    Gepetto Team members", per its README.md). Its STL files are in neither mm nor m: each
    URDF visual carries its own scale (~0.006, per axis), which is applied here. Facing the
    robot (-x1), the human's right is +x2. The bodies are posed from the hand (see
    :class:`HumanRig`): legs and pelvis stand on the floor ``human_standoff`` behind the hand
    (the human side-steps with the carry), the upper body leans forward about the lumbar joint
    just enough to bring the hand within reach, and the right upper arm and forearm solve a
    two-link IK from the shoulder to the hand.
    """
    links = read_urdf(human_dir / "robots" / "human.urdf")
    for name, rgba in (
        ("clothes", [0.25, 0.35, 0.55, 1.0]),
        ("trousers", [0.2, 0.2, 0.24, 1.0]),
        ("shoe", [0.1, 0.08, 0.07, 1.0]),
    ):
        root.asset.add("material", name=name, rgba=rgba)

    # Stand the soles on the floor: the lowest vertex of a foot, in the pelvis frame.
    foot = links["right_foot"].visuals[0]
    sole = (_read_stl_vertices(human_dir / "meshes" / foot.mesh)[:, 1] * foot.scale[1]).min()
    pelvis_height = -float(_zero_pose(links, "right_foot")[1] + foot.xyz[1] + sole)

    placement = {
        "human_legs": _LEGS,
        "human_torso": _TORSO,
        "human_upperarm": ("right_upperarm",),
        "human_forearm": ("right_lowerarm",),
    }
    frame_link = {
        "human_legs": "middle_pelvis",
        "human_torso": "middle_pelvis",
        "human_upperarm": "right_upperarm",
        "human_forearm": "right_lowerarm",
    }
    for body_name, members in placement.items():
        body = root.worldbody.add(
            "body",
            name=body_name,
            mocap=True,
            pos=[1.3, 0.0, pelvis_height],
            quat=world_quat(R_WORLD_HUMAN),
        )
        frame = _zero_pose(links, frame_link[body_name])
        for member in members:
            material = _MATERIALS.get(member, "clothes")
            offset = _zero_pose(links, member) - frame
            add_mesh_geoms(root, body, links[member].visuals, offset, material, human_dir)

    shoulder = _zero_pose(links, "right_upperarm") - _zero_pose(links, "middle_pelvis")
    upper_arm = float(np.linalg.norm(links["right_lowerarm_virtual"].xyz))
    forearm = float(np.linalg.norm(links["right_hand_virtual"].xyz))
    return RigSpec(pelvis_height, shoulder, upper_arm, forearm + GRIP)


class HumanRig:
    """Poses the human's visual mocap bodies around a hand position, every tick.

    Written on Python floats rather than small NumPy arrays: it runs at 1 kHz, and on 3-vectors
    NumPy's call overhead would cost more than the physics step.
    """

    def __init__(self, spec: RigSpec, mocap: dict[str, int], hand_mocap: int, standoff: float):
        self._legs, self._torso = mocap["human_legs"], mocap["human_torso"]
        self._upper, self._fore = mocap["human_upperarm"], mocap["human_forearm"]
        self._hand = hand_mocap
        self._standoff = standoff
        self._pelvis_height = spec.pelvis_height
        self._l1, self._l2 = spec.upper_arm, spec.forearm
        # The right shoulder relative to the lumbar joint, upright, in world axes.
        self._shoulder = tuple(float(v) for v in R_WORLD_HUMAN @ spec.shoulder)
        self._lateral = self._shoulder[1] - _MEDIAL
        self._reach = 0.98 * (self._l1 + self._l2)
        self._upright = tuple(float(v) for v in world_quat(R_WORLD_HUMAN))

    def _shoulder_at(self, pivot, lean: float) -> tuple[float, float, float]:
        # Leaning forward turns the upper body about +x2 so that up (+z) tips towards -x1.
        c, s = math.cos(lean), math.sin(lean)
        x, y, z = self._shoulder
        return (pivot[0] + c * x - s * z, pivot[1] + y, pivot[2] + s * x + c * z)

    def pose(self, data: mujoco.MjData, p_hand: np.ndarray) -> None:
        """Pose the body for the hand at ``p_hand``, shape (3,) [m], world frame."""
        hand = p_hand.tolist()
        pivot = (hand[0] + self._standoff, hand[1] - self._lateral, self._pelvis_height)
        data.mocap_pos[self._legs] = pivot
        data.mocap_pos[self._torso] = pivot

        # Lean no more than needed: the smallest lean that brings the hand within reach. With
        # q = pivot - hand, |shoulder(lean) - hand|^2 = K + A cos(lean) + B sin(lean).
        x, y, z = self._shoulder
        qx, qy, qz = pivot[0] - hand[0], pivot[1] - hand[1], pivot[2] - hand[2]
        k = qx * qx + qy * qy + qz * qz + x * x + y * y + z * z + 2.0 * qy * y
        a, b = 2.0 * (qx * x + qz * z), 2.0 * (qz * x - qx * z)
        slack = self._reach * self._reach - k
        lean = 0.0
        if a > slack:  # out of reach upright
            amplitude = math.hypot(a, b)
            if slack <= -amplitude:
                lean = _MAX_LEAN
            else:
                lean = min(math.atan2(b, a) + math.acos(slack / amplitude), _MAX_LEAN)
        tilt = (math.cos(0.5 * lean), 0.0, -math.sin(0.5 * lean), 0.0)
        data.mocap_quat[self._torso] = _quat_mul(tilt, self._upright)
        forward = (-math.cos(lean), 0.0, -math.sin(lean))  # the torso's anterior axis

        # Two-link IK, shoulder -> hand; out of reach, the arm points at the hand, straight.
        shoulder = self._shoulder_at(pivot, lean)
        distance = max(math.dist(shoulder, hand), 1e-9)
        axis = (
            (hand[0] - shoulder[0]) / distance,
            (hand[1] - shoulder[1]) / distance,
            (hand[2] - shoulder[2]) / distance,
        )
        l1, l2 = self._l1, self._l2
        reach = min(max(distance, abs(l1 - l2) + 1e-6), l1 + l2 - 1e-6)
        along = (l1 * l1 - l2 * l2 + reach * reach) / (2.0 * reach)
        height = math.sqrt(max(l1 * l1 - along * along, 0.0))
        # The elbow bends down, slightly back and out, as when holding a bag in front.
        pole = _unit(_reject((0.4, 0.3, -1.0), axis))
        elbow = (
            shoulder[0] + along * axis[0] + height * pole[0],
            shoulder[1] + along * axis[1] + height * pole[1],
            shoulder[2] + along * axis[2] + height * pole[2],
        )
        wrist_end = (
            shoulder[0] + reach * axis[0],
            shoulder[1] + reach * axis[1],
            shoulder[2] + reach * axis[2],
        )
        self._place(data, self._upper, shoulder, elbow, forward)
        fore = self._place(data, self._fore, elbow, wrist_end, forward)
        data.mocap_quat[self._hand] = fore

    @staticmethod
    def _place(data, mocap: int, start, end, forward) -> tuple[float, float, float, float]:
        # A limb's ISB frame: -y along the limb, x as close to the body's anterior as it can be.
        y = _unit((start[0] - end[0], start[1] - end[1], start[2] - end[2]))
        x = _unit(_reject(forward, y))
        quat = _columns_to_quat(x, y, _cross(x, y))
        data.mocap_pos[mocap] = start
        data.mocap_quat[mocap] = quat
        return quat


def _cross(a, b) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _reject(v, unit) -> tuple[float, float, float]:
    """``v`` less its component along ``unit``."""
    dot = v[0] * unit[0] + v[1] * unit[1] + v[2] * unit[2]
    return (v[0] - dot * unit[0], v[1] - dot * unit[1], v[2] - dot * unit[2])


def _unit(v) -> tuple[float, float, float]:
    norm = max(math.hypot(*v), 1e-12)
    return (v[0] / norm, v[1] / norm, v[2] / norm)


def _quat_mul(a, b) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _columns_to_quat(x, y, z) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of the rotation whose matrix has columns ``x, y, z``."""
    # Shepperd's method: divide by the largest of the four candidate magnitudes.
    trace = x[0] + y[1] + z[2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        return (0.25 * s, (y[2] - z[1]) / s, (z[0] - x[2]) / s, (x[1] - y[0]) / s)
    if x[0] > y[1] and x[0] > z[2]:
        s = 2.0 * math.sqrt(1.0 + x[0] - y[1] - z[2])
        return ((y[2] - z[1]) / s, 0.25 * s, (y[0] + x[1]) / s, (z[0] + x[2]) / s)
    if y[1] > z[2]:
        s = 2.0 * math.sqrt(1.0 + y[1] - x[0] - z[2])
        return ((z[0] - x[2]) / s, (y[0] + x[1]) / s, 0.25 * s, (z[1] + y[2]) / s)
    s = 2.0 * math.sqrt(1.0 + z[2] - x[0] - y[1])
    return ((x[1] - y[0]) / s, (z[0] + x[2]) / s, (z[1] + y[2]) / s, 0.25 * s)


def world_quat(rotation: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation).ravel())
    return quat
