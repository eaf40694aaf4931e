"""The impedance controller against MuJoCo's forward dynamics and the paper's unit mass."""

import dataclasses

import mujoco
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from wam_mic import ImpedanceCommand
from wam_mic.control import (
    ControllerConfig,
    ControlMode,
    ImpedanceController,
    LawParameters,
    reference_law,
    rotation_error,
)
from wam_mic.control.impedance import _cholesky, _solve_cholesky
from wam_mic.errors import InputError
from wam_mic.robot import ArmModel, wam_xml_path
from wam_mic.sim.playback import HandPlayback


@pytest.fixture(scope="module")
def wam():
    return ArmModel()


@pytest.fixture(scope="module")
def mj():
    model = mujoco.MjModel.from_xml_path(str(wam_xml_path()))
    assert np.all(model.dof_damping > 0.0)  # the controller must compensate joint friction
    return model, mujoco.MjData(model)


def _controller(wam, mode, joint_friction=None, **kwargs):
    R_ref = wam.ee_rotation(wam.q_home)
    config = ControllerConfig(mode=mode, **kwargs)
    return ImpedanceController(
        wam.tau_max,
        wam.q_min,
        wam.q_max,
        wam.q_home,
        R_ref,
        config,
        joint_damping=wam.damping,
        joint_friction=joint_friction,
    )


def _command(x_des, k_P=50.0, k_V=10.0, xd_des=(0.0, 0.0, 0.0)):
    return ImpedanceCommand(
        x_des=np.asarray(x_des, float),
        xd_des=np.asarray(xd_des, float),
        K_P=np.diag(np.full(3, k_P)),
        K_V=np.diag(np.full(3, k_V)),
        variance=np.ones(6),
        energy=np.ones(3),
    )


def _mujoco_flange_acceleration(mj, q, qd, tau):
    """Flange linear acceleration [m/s^2] from MuJoCo's forward dynamics under ``tau``."""
    model, data = mj
    data.qpos[:], data.qvel[:], data.ctrl[:] = q, qd, tau
    mujoco.mj_forward(model, data)
    site = model.site("ee_site").id
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, site)
    # Jdot qd by finite differences of J along the motion.
    eps = 1e-7
    data.qpos[:] = q + eps * qd
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    jacp_next = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp_next, None, site)
    return jacp @ data.qacc + (jacp_next - jacp) / eps @ qd


@pytest.mark.parametrize("seed", range(5))
def test_unit_mass_mode_makes_the_flange_accelerate_as_u(wam, mj, seed):
    """Assumption 2 of the paper: with perfect dynamics compensation, xdd = u."""
    rng = np.random.default_rng(seed)
    q = wam.q_home + rng.normal(0.0, 0.15, 7)
    qd = rng.normal(0.0, 0.3, 7)
    controller = _controller(wam, ControlMode.UNIT_MASS)
    state = wam.state(q, qd)
    command = _command(state.x + rng.normal(0.0, 0.01, 3), k_P=40.0, k_V=8.0)
    out = controller.torques(q, qd, state, command)
    assert not out.saturated and not out.fallback
    np.testing.assert_allclose(out.u, command.force(state.x, state.xd), rtol=1e-12)
    xdd = _mujoco_flange_acceleration(mj, q, qd, out.tau)
    np.testing.assert_allclose(xdd, out.u, atol=2e-4 * max(1.0, np.abs(out.u).max()))


def test_impedance_mode_applies_u_as_a_force(wam):
    rng = np.random.default_rng(1)
    q, qd = wam.q_home + rng.normal(0, 0.1, 7), np.zeros(7)
    state = wam.state(q, qd)
    controller = _controller(wam, ControlMode.IMPEDANCE, K_null=0.0, D_null=0.0, K_rot=0.0)
    out = controller.torques(q, qd, state, _command(state.x + np.array([0.02, -0.01, 0.03])))
    np.testing.assert_allclose(out.wrench[:3], out.u)
    np.testing.assert_allclose(out.tau, state.J.T @ out.wrench + state.g, atol=1e-9)


def test_the_impedance_orientation_gains_scale_by_the_lightest_rotational_inertia(wam, mj):
    """Oracle: MuJoCo's mass matrix and rotational Jacobian of the flange's site give the
    rotational mobility J_rot M^-1 J_rot^T; its largest eigenvalue is 1 / the inertia."""
    from wam_mic.control import impedance_config, lightest_rotational_inertia

    model, data = mj
    rng = np.random.default_rng(4)
    for q in (wam.q_home, wam.q_home + rng.normal(0.0, 0.2, 7)):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        jacr = np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, None, jacr, model.site("ee_site").id)
        oracle = 1.0 / np.linalg.eigvalsh(jacr @ np.linalg.solve(M, jacr.T))[-1]
        state = wam.state(q, np.zeros(7))
        inertia = lightest_rotational_inertia(state.J, state.M)
        assert inertia == pytest.approx(oracle, rel=1e-9)
    config = impedance_config(ControllerConfig(), state.J, state.M)
    assert config.mode is ControlMode.IMPEDANCE
    assert (config.K_rot, config.D_rot) == pytest.approx((400.0 * inertia, 40.0 * inertia))
    assert config.D_rot * 1e-3 / inertia < 2.0  # the tick's bound about the lightest axis


def test_posture_torque_stays_in_the_null_space(wam, mj):
    rng = np.random.default_rng(2)
    q, qd = wam.q_home + rng.normal(0, 0.15, 7), rng.normal(0, 0.2, 7)
    state = wam.state(q, qd)
    command = _command(state.x, k_P=30.0, k_V=5.0)
    soft = _controller(wam, ControlMode.UNIT_MASS, K_null=0.0, D_null=0.0)
    stiff = _controller(wam, ControlMode.UNIT_MASS, K_null=25.0, D_null=3.0)
    tau_soft = soft.torques(q, qd, state, command).tau
    tau_stiff = stiff.torques(q, qd, state, command).tau
    assert np.linalg.norm(tau_stiff - tau_soft) > 0.1
    # Different torques, same flange acceleration: the posture task is invisible to the flange.
    np.testing.assert_allclose(
        _mujoco_flange_acceleration(mj, q, qd, tau_stiff),
        _mujoco_flange_acceleration(mj, q, qd, tau_soft),
        atol=1e-4,
    )


def test_rotation_error_is_the_log_map():
    rng = np.random.default_rng(3)
    for angle in (1e-9, 1e-3, 0.5, 2.0, np.pi - 1e-4, np.pi - 1e-8):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
        R_ref = Rotation.from_rotvec(angle * axis).as_matrix() @ R
        error = rotation_error(R_ref, R)
        np.testing.assert_allclose(Rotation.from_rotvec(error).as_matrix(), R_ref @ R.T, atol=1e-6)
        assert np.linalg.norm(error) == pytest.approx(angle, abs=1e-6)


def test_torques_saturate_at_the_actuator_limits(wam):
    q, qd = wam.q_home.copy(), np.zeros(7)
    state = wam.state(q, qd)
    controller = _controller(wam, ControlMode.UNIT_MASS)
    out = controller.torques(q, qd, state, _command(state.x + 1.0, k_P=1e6, k_V=1e3))
    assert out.saturated
    assert np.all(np.abs(out.tau) <= wam.tau_max)
    assert np.any(np.abs(out.tau) == wam.tau_max)


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=60, deadline=None)
@given(
    x_des=st.lists(finite_or_not, min_size=3, max_size=3),
    gains=st.lists(finite_or_not, min_size=2, max_size=2),
    mode=st.sampled_from(list(ControlMode)),
    q_noise=st.lists(st.floats(-3, 3), min_size=7, max_size=7),
)
def test_never_nan_never_beyond_limits(wam, x_des, gains, mode, q_noise):
    q = np.clip(wam.q_home + np.asarray(q_noise), wam.q_min, wam.q_max)
    qd = np.asarray(q_noise)
    state = wam.state(q, qd)
    controller = _controller(wam, mode)
    out = controller.torques(q, qd, state, _command(x_des, k_P=gains[0], k_V=gains[1]))
    assert np.all(np.isfinite(out.tau))
    assert np.all(np.abs(out.tau) <= wam.tau_max)
    if not np.all(np.isfinite(x_des + gains)):
        assert out.fallback


def _random_state(wam, rng, spread):
    q = np.clip(wam.q_home + rng.normal(0.0, spread, 7), wam.q_min, wam.q_max)
    qd = rng.normal(0.0, 0.5, 7)
    return q, qd, wam.state(q, qd)


def _assert_kernel_equals_reference(controller, q, qd, state, command):
    """The compiled kernel's tick against the NumPy reference: torques, u and wrench to
    rounding (atol relative to the largest entry: single entries can be near zero), the
    flags exactly."""
    out = controller.torques(q, qd, state, command)
    expected = reference_law(controller.parameters, q, qd, state, command)
    assert (out.fallback, out.saturated) == (expected.fallback, expected.saturated)
    for name in ("tau", "u", "wrench"):
        value, reference = getattr(out, name), getattr(expected, name)
        scale = max(1.0, np.abs(reference).max())
        np.testing.assert_allclose(value, reference, rtol=0, atol=1e-9 * scale, err_msg=name)
    return out


@pytest.mark.parametrize("mode", list(ControlMode))
def test_the_compiled_law_equals_the_numpy_reference_on_random_states(wam, mode):
    """Cholesky-based Lambda and the applied (not formed) null-space projector give the
    reference's explicit-inverse law to rounding: inside the free range, in the limit
    margins (spread 2 rad), and saturated (stiff commands)."""
    rng = np.random.default_rng(11)
    # Dry friction on every joint, so that its tanh compensation is compared too.
    friction = rng.uniform(0.1, 1.0, 7)
    controller = _controller(wam, mode, friction, payload_force=(0.5, -0.3, 1.5))
    saturated = 0
    for spread in np.repeat([0.15, 0.6, 2.0], 10):
        q, qd, state = _random_state(wam, rng, spread)
        k_P = rng.choice([80.0, 4e4])  # the second saturates
        command = _command(state.x + rng.normal(0.0, 0.02, 3), k_P=k_P, k_V=12.0)
        out = _assert_kernel_equals_reference(controller, q, qd, state, command)
        assert not out.fallback
        saturated += out.saturated
    assert saturated > 0


def test_the_reference_refuses_a_non_finite_command(wam):
    q, qd = wam.q_home.copy(), np.zeros(7)
    state = wam.state(q, qd)
    for mode in ControlMode:
        controller = _controller(wam, mode)
        for command in (_command(state.x, k_P=np.nan), _command([np.inf, 0.0, 0.0])):
            out = _assert_kernel_equals_reference(controller, q, qd, state, command)
            assert out.fallback


def test_the_law_parameters_pack_for_the_kernel_and_back(wam):
    controller = _controller(wam, ControlMode.IMPEDANCE, payload_force=(0.5, -0.3, 1.5))
    p = controller.parameters
    R_ref, constants, joints, unit_mass = p.packed()
    assert constants.shape == (10,) and joints.shape == (6, 7) and unit_mass is False
    np.testing.assert_array_equal(joints[1], wam.q_min + controller.config.limit_margin)
    back = LawParameters.unpacked(R_ref, constants, joints, unit_mass)
    assert back._fields == p._fields
    for name, a, b in zip(p._fields, p, back, strict=True):
        np.testing.assert_array_equal(a, b, err_msg=name)
        assert type(a) is type(b) or isinstance(a, np.ndarray), name


@pytest.mark.parametrize("field", ["x", "xd", "R", "J", "M", "h", "g", "Jdot_qd"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, 1e300])
def test_a_non_finite_state_gives_finite_torques_within_the_limits(wam, field, bad):
    """Finite torques within the limits, fallback and saturation decided as the reference does."""
    q, qd = wam.q_home.copy(), np.full(7, 0.1)
    state = wam.state(q, qd)
    value = np.array(getattr(state, field))
    value.flat[0] = bad
    broken = state._replace(**{field: value})
    for mode in ControlMode:
        controller = _controller(wam, mode)
        out = _assert_kernel_equals_reference(controller, q, qd, broken, _command(state.x))
        assert np.all(np.isfinite(out.tau))
        assert np.all(np.abs(out.tau) <= wam.tau_max)


def test_the_wam_loop_queries_once_per_tick_and_logs_what_it_applied(wam):
    """simulate_arm: the policy reads ``tracked`` once per tick in order, the shaper's gains
    reach the log, the log's hand is the true hand."""
    from wam_mic.sim.loop import simulate_arm

    hand = HandPlayback.held(wam.ee_position(wam.q_home) + np.array([0.4, 0.0, 0.0]), 0.02)
    n_ticks = 21  # 0.02 s at the scene's 1 kHz
    tracked = hand(np.arange(n_ticks) * 1e-3) + 1e-3 * np.arange(n_ticks)[:, None]
    target = wam.ee_position(wam.q_home)
    seen, sent = [], []

    def policy(p_hand):
        seen.append(np.array(p_hand))
        sent.append(_command(target + 1e-3 * len(seen), k_P=40.0 + len(seen), k_V=9.0))
        return sent[-1]

    def halve_stiffness(command, x, xd):
        assert x.shape == xd.shape == (3,)
        return dataclasses.replace(command, K_P=0.5 * command.K_P)

    log = simulate_arm(policy, hand, robot=wam, tracked=tracked, shaper=halve_stiffness)
    assert len(log) == n_ticks
    np.testing.assert_array_equal(np.array(seen), tracked)
    np.testing.assert_array_equal(log.command.x_des, np.array([c.x_des for c in sent]))
    np.testing.assert_array_equal(log.command.K_P, 0.5 * np.array([c.K_P for c in sent]))
    np.testing.assert_array_equal(log.hand, hand(log.time))
    assert np.all(np.isfinite(log.tau)) and np.all(np.abs(log.tau) <= wam.tau_max)
    with pytest.raises(InputError, match="tracked: expected shape"):
        simulate_arm(policy, hand, robot=wam, tracked=tracked[:-1])


def test_the_loops_fast_paths_equal_the_checked_ones(wam):
    """The per-tick shortcuts against their checked or general forms, bit for bit:
    ArmModel.state on the loop's float64 pair (one finiteness test) against lists (the full
    checks), and the scene's joint accessors
    (slices) against MuJoCo's joint addresses."""
    from wam_mic.sim.scene import SceneConfig, build_scene

    rng = np.random.default_rng(3)
    q, qd = wam.q_home + rng.normal(0.0, 0.3, 7), rng.normal(0.0, 0.5, 7)
    fast, checked = wam.state(q, qd), wam.state(list(q), list(qd))
    for name in fast._fields:
        np.testing.assert_array_equal(getattr(fast, name), getattr(checked, name))
    with pytest.raises(InputError, match="qd"):
        wam.state(q, np.full(7, np.nan))
    with pytest.raises(InputError, match="q: "):
        wam.state(np.r_[np.inf, q[1:]], np.zeros(7))

    scene = build_scene(SceneConfig())
    data = mujoco.MjData(scene.model)
    data.qpos[:] = rng.normal(size=scene.model.nq)
    data.qvel[:] = rng.normal(size=scene.model.nv)
    positions, velocities = scene.joint_positions(data), scene.joint_velocities(data)
    np.testing.assert_array_equal(positions, data.qpos[scene.qpos_adr])
    np.testing.assert_array_equal(velocities, data.qvel[scene.dof_adr])
    positions[:] = velocities[:] = 0.0  # copies: the simulation's state is untouched
    assert np.all(scene.joint_positions(data) == data.qpos[scene.qpos_adr])
    assert np.any(data.qpos[scene.qpos_adr] != 0.0) and np.any(data.qvel[scene.dof_adr] != 0.0)


def test_the_compiled_law_factorises_and_solves_as_lapack():
    """The controller's own Cholesky and solves (inside its compiled law) against LAPACK's,
    and its test of definiteness."""
    rng = np.random.default_rng(7)
    for n in (6, 7):
        for _ in range(20):
            B = rng.normal(size=(n, n))
            A = B @ B.T + 0.1 * np.eye(n)
            A_lower = np.tril(A)  # only the lower triangle is read
            L = np.full((n, n), np.nan)
            assert _cholesky(A_lower, L)
            np.testing.assert_allclose(
                L, np.linalg.cholesky(A), rtol=0, atol=1e-13 * np.abs(A).max()
            )
            b = rng.normal(size=n)
            x = b.copy()
            _solve_cholesky(L, x)
            expected = scipy.linalg.cho_solve((np.linalg.cholesky(A), True), b)
            np.testing.assert_allclose(x, expected, rtol=1e-10, atol=1e-12)
        indefinite = np.eye(n)
        indefinite[n - 1, n - 1] = -1e-9
        assert not _cholesky(indefinite, np.empty((n, n)))
        assert not _cholesky(np.full((n, n), np.nan), np.empty((n, n)))


def test_a_non_finite_joint_state_falls_back(wam):
    controller = _controller(wam, ControlMode.UNIT_MASS)
    state = wam.state(wam.q_home, np.zeros(7))
    for q, qd in [(np.r_[np.nan, wam.q_home[1:]], np.zeros(7)), (wam.q_home, np.full(7, np.inf))]:
        out = controller.torques(q, qd, state, _command(state.x))
        assert out.fallback and np.all(np.isfinite(out.tau))
        assert np.all(np.abs(out.tau) <= wam.tau_max)
