"""The bag-carrying scene: the WAM on a pedestal, a table, a two-handled bag and the human."""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np

# dm_control picks its OpenGL backend at import and warns when GLFW finds no display; on a
# headless machine EGL is the backend that works, so choose it before the import.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

import mujoco
from dm_control import mjcf

from wam_mic.assets import wam_xml_path
from wam_mic.errors import InputError

N_JOINTS = 7
"""Joints of the WAM: ``joint1`` .. ``joint7``, driven by ``motor1`` .. ``motor7``."""

SHOULDER_OFFSET = 0.346
"""Height [m] of the WAM's DH frame 0 (the task frame) above its base mounting face."""


BAG = "bag"
HAND = "hand"
TABLE_TOP = "table_top"
CAMERAS = ("side", "front", "ee")
"""Names of the review cameras: a wide side view, a front-left view, and one tracking the EE."""

# contype/conaffinity bits. A pair collides when one's contype meets the other's conaffinity.
# The robot keeps MuJoCo's default (1, 1); the bag uses only bit 2, so robot and bag never touch
# (the bag hangs from the flange; a contact with the wrist would fight the controller), while the
# furniture has both bits and collides with both.
_BAG_BITS = 2
_FURNITURE_BITS = 3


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


@dataclass(frozen=True)
class SceneConfig:
    """What :func:`build_scene` composes. Positions ``*_task`` are in the task frame [m].

    The defaults reproduce the bag-carrying setup of Sec. IV-A with the synthetic
    demonstration of :mod:`wam_mic.demos.synthetic`.
    """

    timestep: float = 0.001
    """Physics step [s]: the 1 kHz of the WAM's torque loop."""
    mount_height: float = 0.85
    """Height [m] of the WAM's base mounting face above the floor (labs use 0.6-0.9 m). At
    0.85 m the task frame is 1.196 m up, the lift starts (x3 = -0.45) at 0.75 m, the knuckle
    height of a standing adult with the arm hanging, and the bag, carried at x3 = -0.18, ends
    above a 0.72 m table, the height of an ordinary desk."""
    bag_mass: float = 0.3
    """Mass of the bag [kg] (the paper's "load with low mass")."""
    bag_size: tuple[float, float, float] = (0.30, 0.14, 0.20)
    """Length (along the handles), width and height [m] of the bag's box."""
    handle_span: float = 0.37
    """Distance [m] between the two grip points: the demonstration's EE-to-hand offset."""
    handle_drop: float = 0.06
    """Height [m] of the grip points above the top of the bag's box."""
    bag_damping: float = 0.02
    """Damping [N s/m, N m s/rad] of the bag's free joint, so its swing about the handle axis
    dies out instead of ringing for the whole run."""
    coupling_solref: tuple[float, float] = (0.005, 1.0)
    """``solref`` (time constant [s], damping ratio) of the two handle constraints: critically
    damped, 5 steps at 1 kHz (MuJoCo's soft constraints need at least 2). Under the bag's weight
    a handle sits well under a millimetre from its grip; behind a moving hand (a mocap body,
    whose velocity the constraint cannot see) it trails by about 2 tc v, 3 mm at the carry's
    peak speed of 0.3 m/s."""
    coupling_solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)
    """``solimp`` (d0, dwidth, width [m]) of the handle constraints: impedance 0.95 at zero
    violation, rising to 0.99 within 1 mm, stiffer than MuJoCo's default (0.9, 0.95)."""
    carry_end_task: tuple[float, float, float] = (0.92, 0.42, -0.18)
    """Hand position where the demonstrated carry ends; the table is placed under the bag there."""
    table_clearance: float = 0.04
    """Gap [m] between the bag's bottom at the carry's end and the table top, which covers the
    demonstrations' variability in lift height (3 % of 0.27 m per standard deviation)."""
    table_size: tuple[float, float] = (0.56, 0.70)
    """Extent of the table top [m] along x1 and x2."""
    table_near_edge: float = 0.12
    """x2 [m] of the table's edge towards the start of the carry: clear of the bag at home
    (x2 = 0) and during the lift (x2 = -0.2), so the bag only passes over it once lifted."""
    human_holds_bag: bool = True
    """Whether the human's hand holds the bag's other handle (its ``connect`` equality is
    active). When not, the robot carries the whole bag and the hand moves freely: for probing
    the robot with the hand away from the demonstrations (Sec. IV-C)."""
    human: bool = True
    """Add the posed human body around the hand (visual only); the hand is always there."""
    human_standoff: float = 0.33
    """Distance [m] along +x1 from the human's hand to the human's pelvis: with the hand at the
    bag's handle, x1 = 0.97, the human stands at x1 = 1.3 facing the robot."""
    wam_xml: Path | None = None
    """The robot's MJCF file; ``None`` finds ``assets/barrett_wam/wam.xml``."""

    def __post_init__(self) -> None:
        for name in ("timestep", "mount_height", "bag_mass", "handle_span", "handle_drop"):
            _check_positive(getattr(self, name), name)
        for name in ("bag_damping", "table_clearance", "human_standoff"):
            _check_nonnegative(getattr(self, name), name)
        _check_vector(self.bag_size, "bag_size", 3, positive=True)
        _check_vector(self.table_size, "table_size", 2, positive=True)
        _check_vector(self.carry_end_task, "carry_end_task", 3)
        _check_vector(self.coupling_solref, "coupling_solref", 2, positive=True)
        _check_vector(self.coupling_solimp, "coupling_solimp", 3, positive=True)
        _check_finite(self.table_near_edge, "table_near_edge")
        if self.coupling_solref[0] < 2.0 * self.timestep:
            raise InputError(
                f"coupling_solref: time constant {self.coupling_solref[0]} s is below two "
                f"timesteps ({2.0 * self.timestep} s), where MuJoCo's soft constraints go unstable"
            )
        if not (0.0 < self.coupling_solimp[0] <= self.coupling_solimp[1] < 1.0):
            raise InputError(
                f"coupling_solimp: need 0 < d0 <= dwidth < 1, got {self.coupling_solimp[:2]}"
            )
        if self.bag_size[0] > self.handle_span + 0.1:
            raise InputError(
                f"bag_size: length {self.bag_size[0]} m overhangs the handle span "
                f"{self.handle_span} m by more than 0.05 m at each end"
            )
        half_width = 0.5 * self.bag_size[1]
        end_x2 = self.carry_end_task[1]
        far_edge = self.table_near_edge + self.table_size[1]
        if not (self.table_near_edge < end_x2 - half_width and end_x2 + half_width < far_edge):
            raise InputError(
                f"table_near_edge: the table spans x2 = [{self.table_near_edge}, {far_edge}] m, "
                f"which does not hold the bag at the carry's end (x2 = {end_x2} +- {half_width})"
            )
        if self.table_size[0] < self.bag_size[0]:
            raise InputError(
                f"table_size: {self.table_size[0]} m along x1 is shorter than the bag "
                f"({self.bag_size[0]} m)"
            )
        if self.table_top_height < 0.1:
            raise InputError(
                f"mount_height: the table top would be {self.table_top_height:.3f} m above the "
                "floor; raise mount_height or carry_end_task[2], or lower the bag's size"
            )

    @property
    def task_frame_height(self) -> float:
        """Height [m] of the task frame (DH frame 0) above the floor."""
        return self.mount_height + SHOULDER_OFFSET

    @property
    def table_top_height(self) -> float:
        """Height [m] of the table top above the floor: the bag's bottom at the carry's end,
        less ``table_clearance``."""
        bag_bottom_task = self.carry_end_task[2] - self.handle_drop - self.bag_size[2]
        return self.task_frame_height + bag_bottom_task - self.table_clearance


def _check_finite(value, name: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise InputError(f"{name}: must be finite, got {value!r}")
    return number


def _check_positive(value, name: str) -> None:
    if _check_finite(value, name) <= 0.0:
        raise InputError(f"{name}: must be > 0, got {value!r}")


def _check_nonnegative(value, name: str) -> None:
    if _check_finite(value, name) < 0.0:
        raise InputError(f"{name}: must be >= 0, got {value!r}")


def _check_vector(value, name: str, size: int, *, positive: bool = False) -> None:
    if not isinstance(value, (tuple, list)) or len(value) != size:
        raise InputError(f"{name}: expected {size} numbers, got {value!r}")
    for item in value:
        if positive:
            _check_positive(item, name)
        else:
            _check_finite(item, name)


@dataclass(frozen=True, eq=False)
class Scene:
    """The compiled bag-carrying scene, with every index the 1 kHz loop needs resolved once.

    Frames: ``task_frame_origin`` is the WAM's DH frame 0 (its shoulder) in world coordinates;
    the task frame's axes are the world's, so ``p_world = task_frame_origin + p_task``. Every
    position a method takes or returns is in the task frame [m]. Methods read and write a
    :class:`mujoco.MjData` of :attr:`model` and never look names up.
    """

    config: SceneConfig
    model: mujoco.MjModel
    """The compiled model."""
    mjcf_root: mjcf.RootElement
    """The composed MJCF, for callers that extend the scene and recompile."""
    task_frame_origin: np.ndarray
    """shape (3,), [m]: the task frame's origin in the world frame (rotation is identity)."""
    home_qpos: np.ndarray
    """shape (7,), [rad]: the WAM's ``home`` keyframe."""
    qpos_adr: np.ndarray
    """shape (7,): addresses in ``qpos`` of joint1..joint7."""
    dof_adr: np.ndarray
    """shape (7,): addresses in ``qvel``/``qfrc_*`` of joint1..joint7."""
    actuator_ids: np.ndarray
    """shape (7,): ids of motor1..motor7 (indices into ``ctrl``)."""
    ctrl_range: np.ndarray
    """shape (7, 2), [N m]: torque limits of motor1..motor7."""
    ee_site_id: int
    ee_body_id: int
    """The body that carries ``ee_site`` (link7): target of :meth:`apply_ee_force`."""
    hand_mocap_id: int
    """Index into ``mocap_pos``/``mocap_quat`` of the human's hand."""
    hand_body_id: int
    hand_site_id: int
    """The grip point of the hand, held to the bag's human handle."""
    bag_body_id: int
    bag_qpos_adr: int
    """Address in ``qpos`` of the bag's free joint (position (3,), then quaternion (4,))."""
    bag_dof_adr: int
    robot_handle_site_id: int
    human_handle_site_id: int
    table_top_geom_id: int
    _wam_prefix: str
    _human: _HumanRig | None = field(repr=False)

    @property
    def bag_mass(self) -> float:
        """Mass [kg] of the bag, for a controller's load compensation."""
        return float(self.model.body_mass[self.bag_body_id])

    @property
    def table_top_height(self) -> float:
        """Height [m] of the table's top surface above the floor (world z)."""
        return self.config.table_top_height

    def wam_name(self, name: str) -> str:
        """The full name in :attr:`model` of the WAM element ``name`` (``"joint1"``, ...)."""
        return self._wam_prefix + name

    def wam_id(self, obj: mujoco.mjtObj, name: str) -> int:
        """Id in :attr:`model` of the WAM element ``name`` of type ``obj`` (not for the hot path).

        Raises:
            InputError: the WAM has no such element.
        """
        index = mujoco.mj_name2id(self.model, obj, self.wam_name(name))
        if index < 0:
            raise InputError(f"name: the WAM has no {obj.name[6:].lower()} {name!r}")
        return index

    def reset(self, data: mujoco.MjData, qpos: np.ndarray | None = None) -> None:
        """Reset ``data``: the WAM at rest holding the bag, the hand at the bag's other handle.

        Args:
            data: the data to reset (of :attr:`model`).
            qpos: joint positions of the WAM, shape (7,) [rad]; ``None`` is the ``home``
                keyframe.

        The bag hangs level, its handle axis along +x1, so the hand sits ``handle_span`` in
        front of the EE. Velocities, controls and applied forces are zero; ``mj_forward`` is run.

        Raises:
            InputError: ``qpos`` is not 7 finite numbers.
        """
        if qpos is None:
            qpos = self.home_qpos
        else:
            qpos = np.asarray(qpos, dtype=float)
            if qpos.shape != (N_JOINTS,) or not np.all(np.isfinite(qpos)):
                raise InputError(f"qpos: expected {N_JOINTS} finite joint positions, got {qpos}")
        mujoco.mj_resetData(self.model, data)
        data.qpos[self.qpos_adr] = qpos
        mujoco.mj_kinematics(self.model, data)
        p_world_ee = data.site_xpos[self.ee_site_id].copy()
        p_world_hand = p_world_ee + np.array([self.config.handle_span, 0.0, 0.0])
        bag = self.bag_qpos_adr
        data.qpos[bag : bag + 3] = 0.5 * (p_world_ee + p_world_hand)
        data.qpos[bag + 3 : bag + 7] = (1.0, 0.0, 0.0, 0.0)
        self.set_hand(data, p_world_hand - self.task_frame_origin)
        mujoco.mj_forward(self.model, data)

    def set_hand(self, data: mujoco.MjData, p_task: np.ndarray, *, pose_human: bool = True) -> None:
        """Move the human's hand (the bag's human handle) to ``p_task``, shape (3,) [m].

        Writes the hand's mocap position and, with ``pose_human`` and the human body in the
        scene, poses that body around the hand (visual only). Meant for every tick: no checks.
        The hand alone costs ~2 us; posing the body ~25 us, about one ``mj_step``, so a loop
        that only renders now and then may pass ``pose_human`` only on the ticks it renders.
        """
        p_world = self.task_frame_origin + p_task
        data.mocap_pos[self.hand_mocap_id] = p_world
        if pose_human and self._human is not None:
            self._human.pose(data, p_world)

    def hand_position(self, data: mujoco.MjData) -> np.ndarray:
        """Commanded position of the hand, shape (3,) [m], task frame."""
        return data.mocap_pos[self.hand_mocap_id] - self.task_frame_origin

    def ee_position(self, data: mujoco.MjData) -> np.ndarray:
        """Position of ``ee_site`` (the tool flange), shape (3,) [m], task frame.

        From the kinematics of the last ``mj_forward``/``mj_step`` (after ``mj_step``, those
        of the state before the step).
        """
        return data.site_xpos[self.ee_site_id] - self.task_frame_origin

    def bag_position(self, data: mujoco.MjData) -> np.ndarray:
        """Position of the bag's frame (midway between its grip points), shape (3,) [m], task
        frame, from the last kinematics."""
        return data.xpos[self.bag_body_id] - self.task_frame_origin

    def handle_positions(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Robot and human grip points of the bag, each shape (3,) [m], task frame."""
        origin = self.task_frame_origin
        return (
            data.site_xpos[self.robot_handle_site_id] - origin,
            data.site_xpos[self.human_handle_site_id] - origin,
        )

    def joint_positions(self, data: mujoco.MjData) -> np.ndarray:
        """Positions of joint1..joint7, shape (7,) [rad] (a copy)."""
        return data.qpos[self.qpos_adr]

    def joint_velocities(self, data: mujoco.MjData) -> np.ndarray:
        """Velocities of joint1..joint7, shape (7,) [rad/s] (a copy)."""
        return data.qvel[self.dof_adr]

    def set_torques(self, data: mujoco.MjData, tau: np.ndarray) -> None:
        """Command motor torques ``tau``, shape (7,) [N m]; MuJoCo clips them to ``ctrl_range``."""
        data.ctrl[self.actuator_ids] = tau

    def apply_ee_force(self, data: mujoco.MjData, f_task: np.ndarray) -> None:
        """Apply the force ``f_task``, shape (3,) [N] in task-frame axes, at ``ee_site``.

        Sets (does not add to) ``xfrc_applied`` of the EE body, which MuJoCo applies at the
        body's centre of mass; the torque ``(p_site - p_com) x f`` moves the line of action to
        the site. It acts from the next ``mj_step`` until changed: pass zeros to remove it.
        Uses the kinematics of the last step, whose lever arm differs from the current one by
        the motion of one step.
        """
        site, com = data.site_xpos[self.ee_site_id], data.xipos[self.ee_body_id]
        lx, ly, lz = site[0] - com[0], site[1] - com[1], site[2] - com[2]
        fx, fy, fz = f_task[0], f_task[1], f_task[2]
        # The cross product written out: np.cross costs ten times the rest of this method.
        data.xfrc_applied[self.ee_body_id] = (
            fx,
            fy,
            fz,
            ly * fz - lz * fy,
            lz * fx - lx * fz,
            lx * fy - ly * fx,
        )

    def warnings(self, data: mujoco.MjData) -> dict[str, int]:
        """MuJoCo's warnings raised so far in ``data``: name -> count, only those raised."""
        return {
            mujoco.mjtWarning(i).name: int(data.warning[i].number)
            for i in range(mujoco.mjtWarning.mjNWARNING)
            if data.warning[i].number > 0
        }


def build_scene(config: SceneConfig | None = None) -> Scene:
    """Compose and compile the bag-carrying scene.

    Composition: the robot's own MJCF file is attached with ``dm_control.mjcf`` to a site on
    top of a pedestal, and every prop (floor, lights, table, bag, hand, human, cameras) is added
    element by element; no scene file is read.

    Coupling: the bag is a rigid free body. Its robot handle is held to the WAM's ``ee_site``
    and its human handle to the hand's grip site by two site-based ``connect`` equalities (ball
    joints: position only, the bag turns freely about either grip), soft as set by
    ``coupling_solref`` and ``coupling_solimp``. Together they fix the EE-to-hand distance to
    ``handle_span`` and leave the bag one swing, about the line through its grips, along which
    it hangs under gravity. For the robot this means: the bag's weight loads the EE (half of it
    at rest, the centre of mass lying midway between the grips; compensate it with
    :attr:`Scene.bag_mass`), and so does any pull or push of the human along the bag, while
    sideways motions of the hand only turn the bag. The bag never collides with the robot.

    Args:
        config: what to build; ``None`` takes the defaults of :class:`SceneConfig`.

    Returns:
        The scene; its :attr:`Scene.model` has a keyframe ``home`` equal to
        :meth:`Scene.reset`.

    Raises:
        FileNotFoundError: the WAM's MJCF file or example-robot-data's human model is missing.
        InputError: the WAM's MJCF lacks one of the names this module relies on.
    """
    config = config or SceneConfig()
    wam_path = Path(config.wam_xml) if config.wam_xml is not None else wam_xml_path()
    wam = mjcf.from_path(str(wam_path))
    home_qpos = _home_qpos(wam)
    # The WAM's keyframe covers its 7 joints only; the scene's own "home" replaces it.
    for key in list(wam.keyframe.key):
        key.remove()

    root = mjcf.RootElement(model="wam_bag_carrying")
    root.option.timestep = config.timestep
    root.option.integrator = wam.option.integrator or "implicitfast"
    root.compiler.angle = "radian"
    _add_environment(root, config)

    pedestal = root.worldbody.add("body", name="pedestal")
    pedestal.add(
        "geom",
        name="pedestal",
        type="cylinder",
        size=[0.12, 0.5 * config.mount_height],
        pos=[0.0, 0.0, 0.5 * config.mount_height],
        rgba=[0.25, 0.25, 0.28, 1.0],
        contype=_FURNITURE_BITS,
        conaffinity=_FURNITURE_BITS,
    )
    mount = pedestal.add("site", name="mount", pos=[0.0, 0.0, config.mount_height], group=4)
    mount.attach(wam)

    _add_table(root, config)
    _add_bag(root, config)
    human_dir = human_description_dir()
    hand = _add_hand(root, human_dir)
    rig_spec = _add_human(root, human_dir) if config.human else None

    root.equality.add(
        "connect",
        name="robot_grip",
        site1=wam.find("site", "ee_site"),
        site2=root.find("site", "robot_handle"),
        solref=list(config.coupling_solref),
        solimp=list(config.coupling_solimp),
    )
    root.equality.add(
        "connect",
        name="human_grip",
        site1=hand.find("site", "hand_grip"),
        site2=root.find("site", "human_handle"),
        active="true" if config.human_holds_bag else "false",
        solref=list(config.coupling_solref),
        solimp=list(config.coupling_solimp),
    )
    _add_cameras(root, config, wam)
    root.keyframe.add("key", name="home")

    model = mujoco.MjModel.from_xml_string(root.to_xml_string(), assets=root.get_assets())
    scene = _resolve(model, root, config, wam, home_qpos, rig_spec)

    # Fill the "home" keyframe with the state reset() produces, so viewers start there too.
    data = mujoco.MjData(model)
    scene.reset(data)
    key = root.keyframe.key[0]
    key.qpos, key.mpos, key.mquat = data.qpos, data.mocap_pos.ravel(), data.mocap_quat.ravel()
    model.key_qpos[0], model.key_mpos[0], model.key_mquat[0] = key.qpos, key.mpos, key.mquat
    return scene


def _home_qpos(wam: mjcf.RootElement) -> np.ndarray:
    """The ``home`` keyframe of the WAM's MJCF, shape (7,) [rad], ordered joint1..joint7."""
    key = wam.find("key", "home")
    if key is None or key.qpos is None:
        raise InputError("wam_xml: the WAM's MJCF has no keyframe 'home' with qpos")
    joints = [j.name for j in wam.find_all("joint")]
    expected = [f"joint{i}" for i in range(1, N_JOINTS + 1)]
    if sorted(joints) != sorted(expected):
        raise InputError(f"wam_xml: expected joints {expected}, found {joints}")
    qpos = np.asarray(key.qpos, dtype=float)
    return np.array([qpos[joints.index(name)] for name in expected])


def _add_environment(root: mjcf.RootElement, config: SceneConfig) -> None:
    """Floor, skybox, lights, and the visual settings for offscreen review."""
    root.visual.headlight.ambient = [0.3, 0.3, 0.3]
    root.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    root.visual.headlight.specular = [0.0, 0.0, 0.0]
    root.visual.get_children("global").offwidth = 1280
    root.visual.get_children("global").offheight = 960
    root.statistic.center = [0.6, 0.2, 0.8]
    root.statistic.extent = 2.0
    root.asset.add(
        "texture",
        name="sky",
        type="skybox",
        builtin="gradient",
        rgb1=[0.55, 0.65, 0.75],
        rgb2=[0.1, 0.1, 0.12],
        width=256,
        height=1536,
    )
    root.asset.add(
        "texture",
        name="floor",
        type="2d",
        builtin="checker",
        rgb1=[0.32, 0.34, 0.36],
        rgb2=[0.26, 0.28, 0.30],
        width=256,
        height=256,
    )
    root.asset.add("material", name="floor", texture="floor", texrepeat=[8, 8], texuniform=True)
    root.worldbody.add(
        "geom",
        name="floor",
        type="plane",
        size=[4.0, 4.0, 0.05],
        material="floor",
        contype=_FURNITURE_BITS,
        conaffinity=_FURNITURE_BITS,
    )
    root.worldbody.add(
        "light",
        name="sun",
        pos=[0.5, -0.5, 3.0],
        dir=[0.0, 0.2, -1.0],
        directional=True,
        diffuse=[0.6, 0.6, 0.6],
        castshadow=True,
    )
    root.worldbody.add(
        "light",
        name="fill",
        pos=[2.5, 1.5, 2.5],
        dir=[-0.7, -0.4, -0.6],
        diffuse=[0.3, 0.3, 0.3],
        castshadow=False,
    )


def _add_table(root: mjcf.RootElement, config: SceneConfig) -> None:
    """A four-legged table centred in x1 under the bag at the carry's end."""
    origin = np.array([0.0, 0.0, config.task_frame_height])
    length, width = config.table_size
    thickness = 0.03
    x_end, _, _ = config.carry_end_task
    centre = origin[:2] + np.array(
        [x_end - 0.5 * config.handle_span, config.table_near_edge + 0.5 * width]
    )
    top = config.table_top_height
    table = root.worldbody.add("body", name="table", pos=[centre[0], centre[1], 0.0])
    wood = root.asset.add("material", name="wood", rgba=[0.55, 0.4, 0.25, 1.0])
    table.add(
        "geom",
        name=TABLE_TOP,
        type="box",
        size=[0.5 * length, 0.5 * width, 0.5 * thickness],
        pos=[0.0, 0.0, top - 0.5 * thickness],
        material=wood,
        contype=_FURNITURE_BITS,
        conaffinity=_FURNITURE_BITS,
    )
    leg = 0.5 * (top - thickness)
    for sx in (-1, 1):
        for sy in (-1, 1):
            table.add(
                "geom",
                name=f"table_leg_{'n' if sx < 0 else 'f'}{'r' if sy < 0 else 'l'}",
                type="box",
                size=[0.025, 0.025, leg],
                material=wood,
                pos=[sx * (0.5 * length - 0.04), sy * (0.5 * width - 0.04), leg],
                contype=_FURNITURE_BITS,
                conaffinity=_FURNITURE_BITS,
            )


def _add_bag(root: mjcf.RootElement, config: SceneConfig) -> None:
    """The free bag: a box below two grip points ``handle_span`` apart along its x axis.

    The body frame is the midpoint of the grip points; the box and its straps hang below.
    Only the box collides (with the furniture, never the robot); its inertia is the solid box's.
    """
    length, width, height = config.bag_size
    half_span = 0.5 * config.handle_span
    z_box = -config.handle_drop - 0.5 * height
    start = config.task_frame_height - 0.5
    bag = root.worldbody.add("body", name=BAG, pos=[0.8, 0.0, start])
    bag.add("joint", name="bag", type="free", damping=config.bag_damping)
    m = config.bag_mass
    bag.add(
        "inertial",
        pos=[0.0, 0.0, z_box],
        mass=m,
        diaginertia=[
            m * (width**2 + height**2) / 12.0,
            m * (length**2 + height**2) / 12.0,
            m * (length**2 + width**2) / 12.0,
        ],
    )
    canvas = root.asset.add("material", name="canvas", rgba=[0.75, 0.35, 0.15, 1.0])
    strap = root.asset.add("material", name="strap", rgba=[0.2, 0.15, 0.1, 1.0])
    bag.add(
        "geom",
        name="bag_box",
        type="box",
        size=[0.5 * length, 0.5 * width, 0.5 * height],
        pos=[0.0, 0.0, z_box],
        material=canvas,
        mass=0.0,
        contype=_BAG_BITS,
        conaffinity=_BAG_BITS,
    )
    box_top = -config.handle_drop
    for side, site in ((-1, "robot_handle"), (1, "human_handle")):
        grip = [side * half_span, 0.0, 0.0]
        bag.add("site", name=site, pos=grip, size=[0.012], rgba=[1.0, 0.8, 0.0, 1.0], group=4)
        for sy in (-1, 1):
            bag.add(
                "geom",
                type="capsule",
                size=[0.006],
                material=strap,
                mass=0.0,
                contype=0,
                conaffinity=0,
                fromto=[*grip, side * (0.5 * length - 0.02), sy * 0.3 * width, box_top],
            )


def _add_hand(root: mjcf.RootElement, human_dir: Path) -> mjcf.Element:
    """The human's right hand: a mocap body whose origin is the grip point.

    Its mesh (visual only: a kinematic hand pushing the robot would do so with unbounded force)
    hangs from the wrist, ``_GRIP`` above the grip along the hand's long axis.
    """
    links = _read_urdf(human_dir / "robots" / "human.urdf")
    hand = root.worldbody.add(
        "body", name=HAND, mocap=True, pos=[1.0, 0.0, 0.8], quat=_quat(_R_WORLD_HUMAN)
    )
    hand.add("site", name="hand_grip", size=[0.012], rgba=[0.0, 0.8, 1.0, 1.0], group=4)
    skin = root.asset.add("material", name="skin", rgba=[0.87, 0.7, 0.58, 1.0])
    _add_meshes(root, hand, links["right_hand"].visuals, (0.0, _GRIP, 0.0), skin, human_dir)
    return hand


# --- The human body ------------------------------------------------------------------------
# In the URDF's zero pose the human stands with the arms hanging; its frames follow the ISB
# convention (x anterior, y superior, z to the right).

_R_WORLD_HUMAN = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
"""Rotation world <- ISB for a human facing -x1: anterior -x1, superior +z, right +x2."""
_GRIP = 0.07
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


def _read_urdf(path: Path) -> dict[str, _Link]:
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


def _add_meshes(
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
class _RigSpec:
    """The human's geometry in its ISB frame [m], and the names of its mocap bodies."""

    pelvis_height: float
    shoulder: np.ndarray
    """shape (3,): right shoulder (upper arm origin) relative to the lumbar joint (= pelvis)."""
    upper_arm: float
    forearm: float


def _add_human(root: mjcf.RootElement, human_dir: Path) -> _RigSpec:
    """The posed human body, as four visual-only mocap bodies; returns its geometry.

    The body is example-robot-data's ``human_description`` (BSD-2-Clause, "original work by
    Gepetto Team members", per its README.md). Its STL files are in neither mm nor m: each
    URDF visual carries its own scale (~0.006, per axis), which is applied here. Facing the
    robot (-x1), the human's right is +x2. The bodies are posed from the hand (see
    :class:`_HumanRig`): legs and pelvis stand on the floor ``human_standoff`` behind the hand
    (the human side-steps with the carry), the upper body leans forward about the lumbar joint
    just enough to bring the hand within reach, and the right upper arm and forearm solve a
    two-link IK from the shoulder to the hand.
    """
    links = _read_urdf(human_dir / "robots" / "human.urdf")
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
            quat=_quat(_R_WORLD_HUMAN),
        )
        frame = _zero_pose(links, frame_link[body_name])
        for member in members:
            material = _MATERIALS.get(member, "clothes")
            offset = _zero_pose(links, member) - frame
            _add_meshes(root, body, links[member].visuals, offset, material, human_dir)

    shoulder = _zero_pose(links, "right_upperarm") - _zero_pose(links, "middle_pelvis")
    upper_arm = float(np.linalg.norm(links["right_lowerarm_virtual"].xyz))
    forearm = float(np.linalg.norm(links["right_hand_virtual"].xyz))
    return _RigSpec(pelvis_height, shoulder, upper_arm, forearm + _GRIP)


class _HumanRig:
    """Poses the human's visual mocap bodies around a hand position, every tick.

    Written on Python floats rather than small NumPy arrays: it runs at 1 kHz, and on 3-vectors
    NumPy's call overhead would cost more than the physics step.
    """

    def __init__(self, spec: _RigSpec, mocap: dict[str, int], hand_mocap: int, standoff: float):
        self._legs, self._torso = mocap["human_legs"], mocap["human_torso"]
        self._upper, self._fore = mocap["human_upperarm"], mocap["human_forearm"]
        self._hand = hand_mocap
        self._standoff = standoff
        self._pelvis_height = spec.pelvis_height
        self._l1, self._l2 = spec.upper_arm, spec.forearm
        # The right shoulder relative to the lumbar joint, upright, in world axes.
        self._shoulder = tuple(float(v) for v in _R_WORLD_HUMAN @ spec.shoulder)
        self._lateral = self._shoulder[1] - _MEDIAL
        self._reach = 0.98 * (self._l1 + self._l2)
        self._upright = tuple(float(v) for v in _quat(_R_WORLD_HUMAN))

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


def _quat(rotation: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation).ravel())
    return quat


def _look_at(eye, target) -> list[float]:
    """``xyaxes`` of a camera at ``eye`` looking at ``target`` with world z up."""
    forward = np.subtract(target, eye, dtype=float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return [*right, *np.cross(right, forward)]


def _add_cameras(root: mjcf.RootElement, config: SceneConfig, wam: mjcf.RootElement) -> None:
    """The review cameras of :data:`CAMERAS`, aimed at the workspace between robot and human."""
    centre = np.array([0.6, 0.2, config.task_frame_height - 0.35])
    side_eye = np.add(centre, [0.05, -2.7, 0.75])
    front_eye = np.add(centre, [1.9, 1.6, 0.9])
    root.worldbody.add(
        "camera", name="side", pos=side_eye, xyaxes=_look_at(side_eye, centre), fovy=50
    )
    root.worldbody.add(
        "camera", name="front", pos=front_eye, xyaxes=_look_at(front_eye, centre), fovy=50
    )
    root.worldbody.add(
        "camera",
        name="ee",
        mode="targetbody",
        target=wam.find("body", "link7"),
        pos=np.add(centre, [0.2, -1.2, 0.5]),
        fovy=40,
    )


def _resolve(
    model: mujoco.MjModel,
    root: mjcf.RootElement,
    config: SceneConfig,
    wam: mjcf.RootElement,
    home_qpos: np.ndarray,
    rig_spec: _RigSpec | None,
) -> Scene:
    """Look every name up once and build the :class:`Scene`."""
    prefix = wam.namescope.name + "/"

    def index(obj: mujoco.mjtObj, name: str) -> int:
        found = mujoco.mj_name2id(model, obj, name)
        if found < 0:
            raise InputError(f"wam_xml: the scene has no {obj.name[6:].lower()} {name!r}")
        return found

    joints = [index(mujoco.mjtObj.mjOBJ_JOINT, f"{prefix}joint{i}") for i in range(1, 8)]
    actuators = [index(mujoco.mjtObj.mjOBJ_ACTUATOR, f"{prefix}motor{i}") for i in range(1, 8)]
    ee_site = index(mujoco.mjtObj.mjOBJ_SITE, prefix + "ee_site")
    shoulder_site = index(mujoco.mjtObj.mjOBJ_SITE, prefix + "shoulder_site")
    hand_body = index(mujoco.mjtObj.mjOBJ_BODY, HAND)
    bag_body = index(mujoco.mjtObj.mjOBJ_BODY, BAG)
    bag_joint = index(mujoco.mjtObj.mjOBJ_JOINT, BAG)

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    origin = data.site_xpos[shoulder_site].copy()
    if not np.allclose(data.site_xmat[shoulder_site], np.eye(3).ravel(), atol=1e-9):
        raise InputError("wam_xml: shoulder_site is rotated relative to the world")

    human = None
    if rig_spec is not None:
        mocap = {
            name: int(model.body_mocapid[index(mujoco.mjtObj.mjOBJ_BODY, name)])
            for name in ("human_legs", "human_torso", "human_upperarm", "human_forearm")
        }
        human = _HumanRig(
            rig_spec, mocap, int(model.body_mocapid[hand_body]), config.human_standoff
        )

    return Scene(
        config=config,
        model=model,
        mjcf_root=root,
        task_frame_origin=_frozen(origin),
        home_qpos=_frozen(home_qpos),
        qpos_adr=_frozen(model.jnt_qposadr[joints]),
        dof_adr=_frozen(model.jnt_dofadr[joints]),
        actuator_ids=_frozen(np.array(actuators)),
        ctrl_range=_frozen(model.actuator_ctrlrange[actuators]),
        ee_site_id=ee_site,
        ee_body_id=int(model.site_bodyid[ee_site]),
        hand_mocap_id=int(model.body_mocapid[hand_body]),
        hand_body_id=hand_body,
        hand_site_id=index(mujoco.mjtObj.mjOBJ_SITE, "hand_grip"),
        bag_body_id=bag_body,
        bag_qpos_adr=int(model.jnt_qposadr[bag_joint]),
        bag_dof_adr=int(model.jnt_dofadr[bag_joint]),
        robot_handle_site_id=index(mujoco.mjtObj.mjOBJ_SITE, "robot_handle"),
        human_handle_site_id=index(mujoco.mjtObj.mjOBJ_SITE, "human_handle"),
        table_top_geom_id=index(mujoco.mjtObj.mjOBJ_GEOM, TABLE_TOP),
        _wam_prefix=prefix,
        _human=human,
    )


def _frozen(array: np.ndarray) -> np.ndarray:
    """A read-only copy of ``array``: the indices of a built scene must not change."""
    copy = np.array(array)
    copy.setflags(write=False)
    return copy
