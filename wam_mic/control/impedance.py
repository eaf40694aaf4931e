"""Cartesian impedance control of the WAM: an ImpedanceCommand and the robot's state to torques.

Works on plain arrays (a :class:`~wam_mic.robot.RobotState`-like object and a command), so it
is tested without a simulator. The translational task is the policy's::

    u = K_P (x_des - x) + K_V (xd_des - xd)                                (Eq. 2)

The flange orientation is held by a fixed rotational stiffness, the redundant degree of
freedom by a posture stiffness in the dynamically consistent null space, and the torques
saturate at the actuator limits. Two dynamics-compensation modes (:class:`ControlMode`):

- ``UNIT_MASS``: ``tau = J^T Lambda (a - Jdot qd) + h(q, qd) + D qd`` with ``a = [u; alpha]``,
  so the flange accelerates as ``xdd = u``: the paper's unit mass, its assumption 2 ("perfect
  dynamics compensation (i.e. inertia, friction, gravity)"). ``Lambda`` is the 6x6
  operational-space inertia, ``D`` the joints' viscous friction.
- ``IMPEDANCE``: ``tau = J^T [u; m] + g(q)``: ``u`` is applied as a force [N] on the real
  arm, whose apparent mass is ``Lambda``; gravity alone is compensated.

Both add ``N^T tau_0`` with ``N^T = I - J^T Jbar^T``, ``Jbar = M^-1 J^T Lambda``, and
``tau_0`` a posture PD towards ``q_posture`` plus a push away from joint limits. ``Lambda``
and ``M^-1 J^T`` come from :func:`wam_mic.robot.operational_space`, the one place they are
computed (Cholesky, damped by ``singular_damping``).

A tick runs at 1 kHz on 3- to 7-element arrays, where NumPy's per-call overhead (a few
hundred ns) outweighs the arithmetic, so the code keeps the calls few and cheap: each
quantity is computed once, the 7x7 projector ``N^T`` is applied as
``J^T Lambda (M^-1 J^T)^T tau_0`` rather than formed, products are ``A.dot(b)`` (the same
BLAS call as ``A @ b``, at half its overhead), and the checks are two, each one call: the
command's finiteness (a policy may send anything) and the torques' bounds (which also
catches a non-finite or overflowing state). Whatever it is fed, the controller returns
finite torques within the limits.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from wam_mic.assets import N_JOINTS
from wam_mic.errors import InputError
from wam_mic.policy.command import ImpedanceCommand, impedance_force
from wam_mic.robot.wam import operational_space


class ControlMode(enum.Enum):
    """How the Cartesian command becomes a wrench; see the module docstring."""

    UNIT_MASS = "unit_mass"
    IMPEDANCE = "impedance"


class ArmState(Protocol):
    """What the controller reads of the robot (:class:`wam_mic.robot.RobotState` has it).

    Read-only members, so that a ``NamedTuple`` such as ``RobotState`` satisfies it.
    """

    @property
    def x(self) -> np.ndarray: ...  # (3,) flange position [m]
    @property
    def xd(self) -> np.ndarray: ...  # (3,) flange linear velocity [m/s]
    @property
    def R(self) -> np.ndarray: ...  # (3, 3) flange orientation
    @property
    def J(self) -> np.ndarray: ...  # (6, 7) flange Jacobian, linear then angular
    @property
    def M(self) -> np.ndarray: ...  # (7, 7) mass matrix [kg m^2]
    @property
    def g(self) -> np.ndarray: ...  # (7,) gravity torques [N m]
    @property
    def h(self) -> np.ndarray: ...  # (7,) C(q, qd) qd + g(q) [N m]
    @property
    def Jdot_qd(self) -> np.ndarray: ...  # (6,) flange acceleration at qdd = 0 [m/s^2, rad/s^2]


@dataclass(frozen=True)
class ControllerConfig:
    """Gains and settings of :class:`ImpedanceController`."""

    mode: ControlMode = ControlMode.UNIT_MASS
    """Dynamics compensation."""
    K_rot: float = 400.0
    """Orientation stiffness: [1/s^2] per unit rotational inertia in ``UNIT_MASS``, [N m/rad]
    in ``IMPEDANCE``."""
    D_rot: float = 40.0
    """Orientation damping: [1/s] in ``UNIT_MASS`` (critical for ``K_rot``), [N m s/rad] in
    ``IMPEDANCE``."""
    K_null: float = 10.0
    """Posture stiffness in the null space, [N m/rad]."""
    D_null: float = 1.0
    """Posture damping in the null space, [N m s/rad]."""
    limit_margin: float = 0.3
    """Distance to a joint limit below which the limit push acts, [rad]."""
    K_limit: float = 30.0
    """Stiffness of the push away from a joint limit, [N m/rad] per rad inside the margin."""
    singular_damping: float = 1e-6
    """Added to the diagonal of ``J M^-1 J^T`` before inverting it for ``Lambda`` (damped
    least squares), [1/kg], > 0: keeps ``Lambda`` finite at a singularity (see
    :func:`wam_mic.robot.operational_space`)."""
    payload_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Feed-forward force on the flange, task frame, [N]: e.g. the carried bag's weight share,
    upwards, so the policy's (sometimes very soft) stiffness does not have to hold it."""


class ControlOutput(NamedTuple):
    """One tick of the controller (a ``NamedTuple``: built every tick, at a third of a frozen
    dataclass's cost)."""

    tau: np.ndarray
    """Joint torques after saturation, shape (7,), [N m]."""
    u: np.ndarray
    """Policy's translational command ``K_P (x_des - x) + K_V (xd_des - xd)``, shape (3,)."""
    wrench: np.ndarray
    """Task-space wrench ``F`` applied through ``J^T``, shape (6,), [N, N m]."""
    saturated: bool
    """Whether any joint torque was clipped to its limit."""
    fallback: bool
    """Whether the controller fell back to gravity compensation: the command was not finite,
    or the torques came out non-finite (a non-finite, overflowing or non-physical state)."""


def rotation_error(R_ref: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rotation vector of ``R_ref R^T``, shape (3,), [rad], in the frame of both rotations'
    columns: the rotation that takes ``R`` to ``R_ref`` (log map, robust near 0 and pi)."""
    return np.array(_log_map(R_ref, R))


def _log_map(R_ref: np.ndarray, R: np.ndarray) -> tuple[float, float, float]:
    """:func:`rotation_error` as three Python floats."""
    E = R_ref.dot(R.T)
    # Python floats: a 3x3 log map costs less in scalars than in NumPy calls.
    (e00, e01, e02), (e10, e11, e12), (e20, e21, e22) = E.tolist()
    cos = min(max(0.5 * (e00 + e11 + e22 - 1.0), -1.0), 1.0)
    angle = math.acos(cos)
    skew = (0.5 * (e21 - e12), 0.5 * (e02 - e20), 0.5 * (e10 - e01))
    if angle < 1e-6:
        return skew  # sin(angle) ~ angle: the skew part is the rotation vector
    if np.pi - angle < 1e-3:
        # Near pi the skew part vanishes; the symmetric part cos I + (1 - cos) n n^T gives
        # the axis n up to sign, and the (small) skew part gives the sign.
        nn = (0.5 * (E + E.T) - cos * np.eye(3)) / (1.0 - cos)
        k = int(np.argmax(np.diag(nn)))
        axis = nn[:, k] / np.sqrt(nn[k, k])
        if axis @ np.array(skew) < 0.0:
            axis = -axis
        e0, e1, e2 = (angle * axis).tolist()
        return e0, e1, e2
    scale = angle / math.sin(angle)
    return scale * skew[0], scale * skew[1], scale * skew[2]


class ImpedanceController:
    """Torques ``tau`` (7,) [N m] from a command and the arm's state, saturated at ``tau_max``.

    Args:
        tau_max: torque limits, shape (7,), [N m], > 0.
        q_min, q_max: joint limits, shape (7,), [rad].
        q_posture: posture the null space is pulled towards, shape (7,), [rad].
        R_ref: flange orientation to hold, shape (3, 3).
        config: gains and mode.
        joint_damping: viscous joint friction ``D``, shape (7,), [N m s/rad], compensated in
            ``UNIT_MASS`` mode (default: none).
    """

    def __init__(
        self,
        tau_max,
        q_min,
        q_max,
        q_posture,
        R_ref,
        config: ControllerConfig | None = None,
        joint_damping=None,
    ):
        self.config = config or ControllerConfig()
        self.tau_max = np.asarray(tau_max, dtype=float).copy()
        self.q_min = np.asarray(q_min, dtype=float).copy()
        self.q_max = np.asarray(q_max, dtype=float).copy()
        self.q_posture = np.asarray(q_posture, dtype=float).copy()
        self.R_ref = np.asarray(R_ref, dtype=float).copy()
        self._payload = np.r_[self.config.payload_force, 0.0, 0.0, 0.0]  # force, no torque
        self.joint_damping = (
            np.zeros(N_JOINTS) if joint_damping is None else np.asarray(joint_damping, float)
        )
        if np.any(self.tau_max <= 0) or self.tau_max.shape != (N_JOINTS,):
            raise ValueError("tau_max: expected 7 positive torque limits")
        # Constant per controller: computed once, not every tick.
        c = self.config
        self._tau_min = -self.tau_max
        self._q_free_min = self.q_min + c.limit_margin  # the limit push acts below / above
        self._q_free_max = self.q_max - c.limit_margin
        self._free_range = list(
            zip(self._q_free_min.tolist(), self._q_free_max.tolist(), strict=True)
        )

    def _posture_torque(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        c = self.config
        tau_0 = c.K_null * (self.q_posture - q) - c.D_null * qd
        # Push out of the margin near each limit: clipping q to the free range moves it by
        # (q_min + margin - q) below it, -(q - (q_max - margin)) above it, 0 inside. Inside
        # (the common tick, tested in Python floats) the push is exactly 0: skipped.
        for value, (low, high) in zip(q.tolist(), self._free_range, strict=True):
            if not low <= value <= high:  # also a NaN
                q_free = np.minimum(np.maximum(q, self._q_free_min), self._q_free_max)
                tau_0 += c.K_limit * (q_free - q)
                break
        return tau_0

    def torques(self, q, qd, state: ArmState, command: ImpedanceCommand) -> ControlOutput:
        """One control tick.

        Args:
            q, qd: joint positions [rad] and velocities [rad/s], shape (7,).
            state: the arm's kinematics and dynamics at ``(q, qd)``.
            command: one (non-batched) command from a policy.
        """
        # Finite but absurd inputs (1e300 m away) overflow to inf: caught, not warned.
        with np.errstate(over="ignore", invalid="ignore"):
            return self.torques_quiet(q, qd, state, command)

    def torques_quiet(self, q, qd, state: ArmState, command: ImpedanceCommand) -> ControlOutput:
        """:meth:`torques` for a caller that holds ``np.errstate(over="ignore",
        invalid="ignore")`` around all its ticks, as the simulation loop does: the same
        torques, without entering that context at every tick (1-2 us of a 1 kHz tick)."""
        # One cheap test of the whole command: a NaN or inf in either factor of a dot
        # product makes it non-finite (NaN * 0 and inf * 0 are NaN); a finite command large
        # enough to overflow it (entries beyond 1e154) falls back too, as its torques would.
        if not math.isfinite(np.vdot(command.K_P, command.K_V) + command.x_des.dot(command.xd_des)):
            return self._fallback(state)
        try:
            return self._torques(q, qd, state, command)
        except InputError:  # M not positive definite: no arm's, but a caller's mistake
            return self._fallback(state)

    def _torques(self, q, qd, state: ArmState, command: ImpedanceCommand) -> ControlOutput:
        c = self.config
        J = state.J
        u = impedance_force(
            command.K_P, command.K_V, command.x_des, command.xd_des, state.x, state.xd
        )
        Lambda, M_inv_JT = operational_space(J, state.M, c.singular_damping)
        # The orientation's PD, alpha = K_rot e_rot - D_rot omega, in Python floats.
        e0, e1, e2 = _log_map(self.R_ref, state.R)
        w0, w1, w2 = J[3:].dot(qd).tolist()
        K, D = c.K_rot, c.D_rot
        a = np.array((*u.tolist(), K * e0 - D * w0, K * e1 - D * w1, K * e2 - D * w2))
        tau_0 = self._posture_torque(q, qd)

        if c.mode is ControlMode.UNIT_MASS:
            wrench = Lambda.dot(a - state.Jdot_qd) + self._payload
            bias = state.h + self.joint_damping * qd
        else:
            wrench = a + self._payload
            bias = state.g
        # N^T tau_0 = tau_0 - J^T Jbar^T tau_0: the posture torque in the dynamically consistent
        # null space, Jbar^T = Lambda (M^-1 J^T)^T; applied, not formed as a 7x7 matrix.
        tau = J.T.dot(wrench - Lambda.dot(M_inv_JT.T.dot(tau_0))) + bias + tau_0
        # One test for the common tick: within the limits, hence finite (NaN compares False).
        if (np.abs(tau) <= self.tau_max).all():
            return ControlOutput(tau, u, wrench, False, False)  # by position: 0.3 us less
        if not np.isfinite(tau).all():
            return self._fallback(state)
        clipped = np.minimum(np.maximum(tau, self._tau_min), self.tau_max)
        return ControlOutput(tau=clipped, u=u, wrench=wrench, saturated=True, fallback=False)

    def _fallback(self, state: ArmState) -> ControlOutput:
        """Gravity compensation alone (or zero torque if even that is not finite)."""
        g = np.asarray(state.g, dtype=float)
        tau = np.clip(g, -self.tau_max, self.tau_max) if np.all(np.isfinite(g)) else np.zeros(7)
        return ControlOutput(
            tau=tau, u=np.zeros(3), wrench=np.zeros(6), saturated=False, fallback=True
        )
