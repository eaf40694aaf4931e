"""Control: an ImpedanceCommand and the robot's state to joint torques (plain arrays)."""

from wam_mic.control.impedance import (
    ControllerConfig,
    ControlMode,
    ControlOutput,
    ImpedanceController,
    impedance_config,
    lightest_rotational_inertia,
)
from wam_mic.control.reference import ArmState, LawParameters, reference_law
from wam_mic.rotation import rotation_error

__all__ = [
    "ArmState",
    "ControlMode",
    "ControlOutput",
    "ControllerConfig",
    "ImpedanceController",
    "LawParameters",
    "impedance_config",
    "lightest_rotational_inertia",
    "reference_law",
    "rotation_error",
]
