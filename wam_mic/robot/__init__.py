"""The robot layer: arm descriptions (plain data, :mod:`wam_mic.robot.description`), and their
kinematics and dynamics on Pinocchio (:mod:`wam_mic.robot.arm`, Pinocchio's only importer).

The descriptions import no Pinocchio, so a scenario names its arm and is checked without it;
the Pinocchio half (``ArmModel`` and the functions of :mod:`~wam_mic.robot.arm`) is imported
on first use of one of its names (PEP 562).
"""

from typing import TYPE_CHECKING

from wam_mic._lazy import lazy_exports
from wam_mic.assets import ASSETS_ENV, wam_xml_path
from wam_mic.robot.description import (
    PANDA,
    ROBOTS,
    TASK_FRAME_HEIGHT,
    WAM,
    XARM7,
    ModelFile,
    RobotDescription,
    robot_description,
)

if TYPE_CHECKING:
    from wam_mic.robot.arm import (
        ArmModel,
        OperationalSpace,
        RobotState,
        operational_space,
        task_inertia,
    )

_ARM = {
    name: "wam_mic.robot.arm"
    for name in ("ArmModel", "OperationalSpace", "RobotState", "operational_space", "task_inertia")
}

__all__ = [
    "ASSETS_ENV",
    "PANDA",
    "ROBOTS",
    "TASK_FRAME_HEIGHT",
    "WAM",
    "XARM7",
    "ArmModel",
    "ModelFile",
    "OperationalSpace",
    "RobotDescription",
    "RobotState",
    "operational_space",
    "robot_description",
    "task_inertia",
    "wam_xml_path",
]

__getattr__, __dir__ = lazy_exports(__name__, _ARM)
