"""The robot layer: Barrett WAM kinematics and dynamics on Pinocchio (its only importer)."""

from wam_mic.assets import ASSETS_ENV, wam_xml_path
from wam_mic.robot.wam import (
    N_JOINTS,
    MjcfLimits,
    OperationalSpace,
    RobotState,
    WamModel,
    operational_space,
    read_mjcf_limits,
    task_inertia,
)

__all__ = [
    "ASSETS_ENV",
    "N_JOINTS",
    "MjcfLimits",
    "OperationalSpace",
    "RobotState",
    "WamModel",
    "operational_space",
    "read_mjcf_limits",
    "task_inertia",
    "wam_xml_path",
]
