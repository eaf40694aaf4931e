"""Cartesian impedance control of an arm: an ImpedanceCommand and the robot's state to torques.

Works on plain arrays (a :class:`~wam_mic.robot.RobotState`-like object and a command), so it
is tested without a simulator. The translational task is the policy's::

    u = K_P (x_des - x) + K_V (xd_des - xd)                                (Eq. 2)

The flange orientation is held by a fixed rotational stiffness, the redundant degree of
freedom by a posture stiffness in the dynamically consistent null space, and the torques
saturate at the actuator limits. Two dynamics-compensation modes (:class:`ControlMode`):

- ``UNIT_MASS``: ``tau = J^T Lambda (a - Jdot qd) + h(q, qd) + D qd + F_c tanh(qd / v_f)``
  with ``a = [u; alpha]``, so the flange accelerates as ``xdd = u``: the paper's unit mass,
  its assumption 2 ("perfect dynamics compensation (i.e. inertia, friction, gravity)").
  ``Lambda`` is the 6x6 operational-space inertia, ``D`` and ``F_c`` the joints' viscous and
  dry friction (``F_c`` smoothed over ``v_f``, so that it vanishes at rest).
- ``IMPEDANCE``: ``tau = J^T [u; m] + g(q)``: ``u`` is applied as a force [N] on the real
  arm, whose apparent mass is ``Lambda``; gravity alone is compensated. The orientation
  gains are then physical; :func:`impedance_config` derives them from per-unit-inertia ones
  and the arm's wrist, as a scenario's ``compensation = "impedance"`` does.

Both add ``N^T tau_0`` with ``N^T = I - J^T Jbar^T``, ``Jbar = M^-1 J^T Lambda``, and
``tau_0`` a posture PD towards ``q_posture`` plus a push away from joint limits. ``Lambda =
(J M^-1 J^T + singular_damping I)^-1`` comes from two Cholesky factorisations, as in
:func:`wam_mic.robot.operational_space` (no explicit inverse); a matrix that is not positive
definite makes the controller fall back to gravity compensation.

A tick runs at 1 kHz on arrays of 3 to n elements (n joints, any number), where each NumPy
or LAPACK call from Python costs more than its arithmetic, so the whole law is one compiled
kernel (:mod:`wam_mic._jit`): one call a tick, its loops written in the order of the
equations above. Its readable reference, the same law in NumPy on one screen, is
:func:`wam_mic.control.reference.reference_law` (the tests compare the two on random states);
with ``NUMBA_DISABLE_JIT=1`` the kernel runs as Python, to step through in a debugger. The
projector ``N^T`` is applied as ``J^T Lambda (M^-1 J^T)^T tau_0``, never formed. Whatever it
is fed (a NaN, an infinity, a number that overflows), the controller returns finite torques
within the limits.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from wam_mic._jit import BOOL, IN_1D, IN_2D, INT, OUT_1D, kernel
from wam_mic.control.reference import ArmState, ControlOutput, LawParameters, gravity_fallback
from wam_mic.policy.command import ImpedanceCommand
from wam_mic.rotation import NEAR_PI, SMALL_ANGLE


class ControlMode(enum.Enum):
    """How the Cartesian command becomes a wrench; see the module docstring."""

    UNIT_MASS = "unit_mass"
    IMPEDANCE = "impedance"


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
    :func:`wam_mic.robot.operational_space`, which computes the same ``Lambda``)."""
    payload_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Feed-forward force on the flange, task frame, [N]: e.g. the carried bag's weight share,
    upwards, so the policy's (sometimes very soft) stiffness does not have to hold it."""
    friction_velocity: float = 0.01
    """``v_f`` of the dry-friction compensation ``F_c tanh(qd / v_f)``, [rad/s], > 0: it gives
    76 % of ``F_c`` at 0.01 rad/s and fades to zero at rest, where a sign function would
    chatter."""


def lightest_rotational_inertia(J: ArrayLike, M: ArrayLike) -> float:
    """The flange's smallest apparent rotational inertia [kg m^2] at an arm state: ``1 /
    lambda_max(J_rot M^-1 J_rot^T)``, the inertia a moment meets about the axis the arm
    turns most easily, its translation free. ``J`` (6, n) the flange Jacobian (linear, then
    angular), ``M`` (n, n) the mass matrix (symmetric positive definite)."""
    J_rot = np.asarray(J, dtype=float)[3:]
    mobility = J_rot @ np.linalg.solve(np.asarray(M, dtype=float), J_rot.T)
    return float(1.0 / np.linalg.eigvalsh(0.5 * (mobility + mobility.T))[-1])


def impedance_config(config: ControllerConfig, J: ArrayLike, M: ArrayLike) -> ControllerConfig:
    """``config`` in ``IMPEDANCE`` mode, its orientation gains ``K_rot`` [1/s^2] and ``D_rot``
    [1/s], given per unit rotational inertia as ``UNIT_MASS`` reads them, made physical
    ([N m/rad], [N m s/rad]) for the arm at the state ``(J, M)``: times
    :func:`lightest_rotational_inertia`. About that axis the flange's orientation then rings
    as it would per unit inertia, within the tick's bound ``D_rot dt / I < 2``; the same
    numbers as plain N m/rad would pass it on a wrist of a few grams m^2 and make the
    torques flip between their limits every tick. Heavier axes are held more softly."""
    inertia = lightest_rotational_inertia(J, M)
    return dataclasses.replace(
        config,
        mode=ControlMode.IMPEDANCE,
        K_rot=config.K_rot * inertia,
        D_rot=config.D_rot * inertia,
    )


class ImpedanceController:
    """Torques ``tau`` (n,) [N m] from a command and the arm's state, saturated at ``tau_max``.

    Args:
        tau_max: torque limits, shape (n,), [N m], > 0.
        q_min: lower joint limits, shape (n,), [rad].
        q_max: upper joint limits, shape (n,), [rad].
        q_posture: posture the null space is pulled towards, shape (n,), [rad].
        R_ref: flange orientation to hold, shape (3, 3).
        config: gains and mode.
        joint_damping: viscous joint friction ``D``, shape (n,), [N m s/rad], compensated in
            ``UNIT_MASS`` mode (default: none).
        joint_friction: dry joint friction ``F_c``, shape (n,), [N m], compensated in
            ``UNIT_MASS`` mode as ``F_c tanh(qd / v_f)`` (default: none).
    """

    def __init__(
        self,
        tau_max: ArrayLike,
        q_min: ArrayLike,
        q_max: ArrayLike,
        q_posture: ArrayLike,
        R_ref: ArrayLike,
        config: ControllerConfig | None = None,
        joint_damping: ArrayLike | None = None,
        joint_friction: ArrayLike | None = None,
    ):
        self.config = config or ControllerConfig()
        self.tau_max = np.asarray(tau_max, dtype=float).copy()
        self.q_min = np.asarray(q_min, dtype=float).copy()
        self.q_max = np.asarray(q_max, dtype=float).copy()
        self.q_posture = np.asarray(q_posture, dtype=float).copy()
        self.R_ref = np.asarray(R_ref, dtype=float).copy()
        n = len(self.tau_max)
        self.joint_damping = (
            np.zeros(n) if joint_damping is None else np.asarray(joint_damping, float)
        )
        if self.tau_max.ndim != 1 or n == 0 or np.any(self.tau_max <= 0):
            raise ValueError("tau_max: expected one positive torque limit per joint")
        self.joint_friction = (
            np.zeros(n) if joint_friction is None else np.asarray(joint_friction, float)
        )
        if not self.config.friction_velocity > 0.0:
            raise ValueError("friction_velocity: must be > 0 rad/s")
        for name in ("q_min", "q_max", "q_posture", "joint_damping", "joint_friction"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"{name}: expected shape ({n},) like tau_max")
        c = self.config
        self.parameters = LawParameters(
            K_rot=c.K_rot,
            D_rot=c.D_rot,
            K_null=c.K_null,
            D_null=c.D_null,
            K_limit=c.K_limit,
            singular_damping=c.singular_damping,
            payload_force=np.array(c.payload_force, dtype=float),
            q_posture=self.q_posture,
            q_low=self.q_min + c.limit_margin,  # the limit push acts below / above these
            q_high=self.q_max - c.limit_margin,
            tau_max=self.tau_max,
            joint_damping=self.joint_damping,
            joint_friction=self.joint_friction,
            friction_velocity=c.friction_velocity,
            R_ref=self.R_ref,
            unit_mass=c.mode is ControlMode.UNIT_MASS,
        )
        """The law's constants, typed: what :func:`~wam_mic.control.reference.reference_law`
        reads, and, flattened once here, the compiled kernel."""
        self._packed = self.parameters.packed()

    def torques(
        self, q: ArrayLike, qd: ArrayLike, state: ArmState, command: ImpedanceCommand
    ) -> ControlOutput:
        """One control tick: one call of the compiled law.

        Args:
            q: joint positions, shape (n,), [rad].
            qd: joint velocities, shape (n,), [rad/s].
            state: the arm's kinematics and dynamics at ``(q, qd)``.
            command: one (non-batched) command from a policy.
        """
        arrays = (
            q,
            qd,
            state.x,
            state.xd,
            state.R,
            state.J,
            state.M,
            state.h,
            state.g,
            state.Jdot_qd,
            command.K_P,
            command.K_V,
            command.x_des,
            command.xd_des,
        )
        n = len(self.tau_max)
        out = np.empty(n + 9)  # tau (n), u (3), wrench (6): ControlOutput views it
        constants = (*self._packed, out)
        try:
            status = _control_law(*arrays, *constants)
        except TypeError:  # not float64 arrays (lists, integers): converted, then the law
            law: Callable[..., int] = _control_law  # a list's length is not typed
            status = law(*[np.asarray(a, dtype=float) for a in arrays], *constants)
        if status == _FALLBACK:
            return self._fallback(state)
        return ControlOutput(out[:n], out[n : n + 3], out[n + 3 :], status == _SATURATED, False)

    def _fallback(self, state: ArmState) -> ControlOutput:
        """Gravity compensation alone (or zero torque if even that is not finite)."""
        return gravity_fallback(state.g, self.tau_max)


@kernel()
def _cholesky(A, L):
    """``A = L L^T`` for a symmetric ``A`` (n, n), reading its lower triangle, into ``L``;
    ``False`` if ``A`` is not positive definite (a pivot <= 0, or not finite)."""
    n = A.shape[0]
    for j in range(n):
        pivot = A[j, j]
        for k in range(j):
            pivot -= L[j, k] * L[j, k]
        if not pivot > 0.0 or not math.isfinite(pivot):
            return False
        L[j, j] = math.sqrt(pivot)
        for i in range(j + 1, n):
            value = A[i, j]
            for k in range(j):
                value -= L[i, k] * L[j, k]
            L[i, j] = value / L[j, j]
        for i in range(j):
            L[i, j] = 0.0
    return True


@kernel()
def _solve_lower(L, b):
    """``b <- L^-1 b`` for a lower-triangular ``L`` (n, n): forward substitution."""
    for i in range(L.shape[0]):
        value = b[i]
        for k in range(i):
            value -= L[i, k] * b[k]
        b[i] = value / L[i, i]


@kernel()
def _solve_cholesky(L, b):
    """``b <- (L L^T)^-1 b``: forward, then back substitution."""
    _solve_lower(L, b)
    for i in range(L.shape[0] - 1, -1, -1):
        value = b[i]
        for k in range(i + 1, L.shape[0]):
            value -= L[k, i] * b[k]
        b[i] = value / L[i, i]


@kernel()
def _log_map(R_ref, R, e):
    """:func:`wam_mic.rotation.rotation_error` compiled for the tick: the rotation vector of
    ``R_ref R^T``, shape (3,) [rad], into ``e``, by the same steps (tests/test_rotation.py
    compares the two)."""
    E = np.empty((3, 3))  # R_ref R^T
    for i in range(3):
        for j in range(3):
            E[i, j] = R_ref[i, 0] * R[j, 0] + R_ref[i, 1] * R[j, 1] + R_ref[i, 2] * R[j, 2]
    cos = min(max(0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0), -1.0), 1.0)
    angle = math.acos(cos)
    e[0] = 0.5 * (E[2, 1] - E[1, 2])
    e[1] = 0.5 * (E[0, 2] - E[2, 0])
    e[2] = 0.5 * (E[1, 0] - E[0, 1])
    if angle < SMALL_ANGLE:
        return  # sin(angle) ~ angle: the skew part is the rotation vector
    if math.pi - angle < NEAR_PI:
        # Near pi the skew part vanishes; the symmetric part cos I + (1 - cos) n n^T gives
        # the axis n up to sign, and the (small) skew part gives the sign.
        k = 0
        for i in range(1, 3):
            if E[i, i] > E[k, k]:
                k = i
        nn_kk = (E[k, k] - cos) / (1.0 - cos)
        axis = np.empty(3)
        for i in range(3):
            nn_ik = (0.5 * (E[i, k] + E[k, i]) - (cos if i == k else 0.0)) / (1.0 - cos)
            axis[i] = nn_ik / math.sqrt(nn_kk)
        if axis[0] * e[0] + axis[1] * e[1] + axis[2] * e[2] < 0.0:
            for i in range(3):
                axis[i] = -axis[i]
        for i in range(3):
            e[i] = angle * axis[i]
        return
    scale = angle / math.sin(angle)
    for i in range(3):
        e[i] *= scale


_WITHIN_LIMITS, _SATURATED, _FALLBACK = 0, 1, 2
"""What :func:`_control_law` returns: torques within the limits, clipped to them, or none
(the caller falls back to gravity compensation)."""


_LAW = INT(
    *(IN_1D, IN_1D),  # q, qd
    *(IN_1D, IN_1D, IN_2D, IN_2D, IN_2D, IN_1D, IN_1D, IN_1D),  # x, xd, R, J, M, h, g, Jdot_qd
    *(IN_2D, IN_2D, IN_1D, IN_1D),  # K_P, K_V, x_des, xd_des
    *(IN_2D, IN_1D, IN_2D, BOOL, OUT_1D),  # R_ref, constants, joints, unit_mass, out
)


@kernel(_LAW)
def _control_law(
    q,
    qd,
    x,
    xd,
    R,
    J,
    M,
    h,
    g,
    Jdot_qd,
    K_P,
    K_V,
    x_des,
    xd_des,
    R_ref,
    constants,
    joints,
    unit_mass,
    out,
):
    """The module docstring's law, into ``out`` (n + 9,): ``tau`` (n) [N m], ``u`` (3),
    ``wrench`` (6), for an arm of ``n = len(q)`` joints. Returns :data:`_WITHIN_LIMITS`,
    :data:`_SATURATED` or :data:`_FALLBACK`.

    ``R_ref, constants, joints, unit_mass`` are :meth:`LawParameters.packed
    <wam_mic.control.reference.LawParameters.packed>`: ``constants`` (10,) ``K_rot, D_rot,
    K_null, D_null, K_limit, singular_damping``, the payload force (3) and ``v_f``;
    ``joints`` (6, n) ``q_posture``, the free range's lower and upper ends, ``tau_max``, the
    joint damping ``D`` and the dry friction ``F_c``.
    :func:`~wam_mic.control.reference.reference_law` is the same law in NumPy.
    """
    # The command, tested as a whole: a NaN or inf in either factor of a product makes the
    # sum non-finite (NaN * 0 is NaN), and so does a finite command large enough to overflow.
    check = 0.0
    for i in range(3):
        check += x_des[i] * xd_des[i]
        for j in range(3):
            check += K_P[i, j] * K_V[i, j]
    if not math.isfinite(check):
        return _FALLBACK
    K_rot, D_rot, K_null, D_null, K_limit, damping = constants[:6]
    n = q.shape[0]

    # u = K_P (x_des - x) + K_V (xd_des - xd)                                     (Eq. 2)
    a = np.empty(6)  # [u; alpha], the task-space acceleration (or wrench) command
    for i in range(3):
        a[i] = 0.0
        for j in range(3):
            a[i] += K_P[i, j] * (x_des[j] - x[j]) + K_V[i, j] * (xd_des[j] - xd[j])
    # alpha = K_rot e_rot - D_rot omega, omega = J_rot qd
    e_rot = np.empty(3)
    _log_map(R_ref, R, e_rot)
    for i in range(3):
        omega = 0.0
        for k in range(n):
            omega += J[3 + i, k] * qd[k]
        a[3 + i] = K_rot * e_rot[i] - D_rot * omega

    # M = L L^T; A = L^-1 J^T, so that J M^-1 J^T = A^T A; A^T A + damping I = C C^T.
    L = np.empty((n, n))
    if not _cholesky(M, L):
        return _FALLBACK
    A = np.empty((n, 6))
    for c in range(6):
        for k in range(n):
            A[k, c] = J[c, k]
        _solve_lower(L, A[:, c])
    S = np.empty((6, 6))
    for i in range(6):
        for j in range(i + 1):
            S[i, j] = 0.0
            for k in range(n):
                S[i, j] += A[k, i] * A[k, j]
        S[i, i] += damping
    C = np.empty((6, 6))
    if not _cholesky(S, C):
        return _FALLBACK

    # tau_0: the posture PD, and the push out of the margin near each joint limit.
    q_posture, q_low, q_high, tau_max, D = joints[0], joints[1], joints[2], joints[3], joints[4]
    F_c = joints[5]
    tau_0 = np.empty(n)
    for k in range(n):
        tau_0[k] = K_null * (q_posture[k] - q[k]) - D_null * qd[k]
        if q[k] < q_low[k]:
            tau_0[k] += K_limit * (q_low[k] - q[k])
        elif q[k] > q_high[k]:
            tau_0[k] += K_limit * (q_high[k] - q[k])

    # The wrench and the bias: UNIT_MASS Lambda (a - Jdot qd) + payload, h + D qd; IMPEDANCE
    # a + payload, g.
    tau = out[:n]
    wrench = out[n + 3 :]
    for i in range(6):
        wrench[i] = a[i]
    if unit_mass:
        for i in range(6):
            wrench[i] -= Jdot_qd[i]
        _solve_cholesky(C, wrench)  # Lambda (a - Jdot qd) = (C C^T)^-1 (a - Jdot qd)
        v_f = constants[9]
        for k in range(n):
            tau[k] = h[k] + D[k] * qd[k] + F_c[k] * math.tanh(qd[k] / v_f) + tau_0[k]
    else:
        for k in range(n):
            tau[k] = g[k] + tau_0[k]
    for i in range(3):
        wrench[i] += constants[6 + i]
    # N^T tau_0 = tau_0 - J^T Jbar^T tau_0, Jbar^T tau_0 = Lambda (M^-1 J^T)^T tau_0, with
    # (M^-1 J^T)^T tau_0 = A^T (L^-1 tau_0).
    y = np.empty(n)
    for k in range(n):
        y[k] = tau_0[k]
    _solve_lower(L, y)
    z = np.empty(6)
    for i in range(6):
        z[i] = 0.0
        for k in range(n):
            z[i] += A[k, i] * y[k]
    _solve_cholesky(C, z)
    # tau = J^T (wrench - Jbar^T tau_0) + bias + tau_0
    for k in range(n):
        for i in range(6):
            tau[k] += J[i, k] * (wrench[i] - z[i])
    for i in range(3):
        out[n + i] = a[i]  # u

    within = True
    for k in range(n):
        if not abs(tau[k]) <= tau_max[k]:  # also a NaN
            within = False
    if within:
        return _WITHIN_LIMITS
    for k in range(n):
        if not math.isfinite(tau[k]):
            return _FALLBACK
        tau[k] = min(max(tau[k], -tau_max[k]), tau_max[k])
    return _SATURATED
