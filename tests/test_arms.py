"""Every registered arm: its MuJoCo model (wam_mic.sim.scene.arm) against Pinocchio built from
the same file (wam_mic.robot.ArmModel), the SRDF's collision pairs, the task's reach, the
unit-mass step response, and ``wam-mic robot export``."""

import dataclasses
import functools

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from wam_mic import ImpedanceCommand
from wam_mic.cli import main
from wam_mic.control import ControllerConfig, ControlMode, ImpedanceController
from wam_mic.robot.arm import ArmModel
from wam_mic.robot.description import FLANGE_SITE, ROBOTS, TASK_SITE, RobotDescription
from wam_mic.robot.srdf import srdf_collision_pairs
from wam_mic.sim import simulate_pointmass
from wam_mic.sim.playback import HandPlayback
from wam_mic.sim.scene.arm import HOME_KEY, arm_mjcf_xml, arm_spec

ARMS = sorted(ROBOTS)
URDF_ARMS = [name for name in ARMS if ROBOTS[name].is_urdf]
N_POSES = 50


@functools.cache
def _arm(name):
    return ArmModel(ROBOTS[name])


DRY_FRICTION_ARMS = [name for name in ARMS if np.any(_arm(name).friction > 0.0)]


@functools.cache
def _model(name):
    return arm_spec(ROBOTS[name], _arm(name).q_home).compile()


def _random_poses(arm, n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(arm.q_min, arm.q_max, (n, arm.n_joints))


def _mujoco_terms(model, data, site, task, q, qd):
    """Flange position in the task frame, 6xN Jacobian, M(q), g(q) and C(q, qd) qd + g."""
    data.qpos[:], data.qvel[:] = q, 0.0
    mujoco.mj_forward(model, data)
    x = data.site_xpos[site] - data.site_xpos[task]
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, jacr, site)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    g = data.qfrc_bias.copy()
    data.qvel[:] = qd
    mujoco.mj_forward(model, data)
    return x, np.vstack([jacp, jacr]), M, g, data.qfrc_bias.copy()


def _max_differences(name, model):
    """Largest |MuJoCo - Pinocchio| of each term over N_POSES random in-limit poses, and the
    largest |Pinocchio| of each (the scale of a relative bound)."""
    arm, description = _arm(name), ROBOTS[name]
    data = mujoco.MjData(model)
    site, task = model.site(description.ee_site).id, model.site(TASK_SITE).id
    rng = np.random.default_rng(1)
    difference, scale = np.zeros(5), np.zeros(5)
    for q in _random_poses(arm, N_POSES, seed=0):
        qd = rng.normal(0.0, 1.0, arm.n_joints)
        ours = (
            arm.ee_position(q),
            arm.jacobian(q),
            arm.mass_matrix(q),
            arm.gravity(q),
            arm.nonlinear_effects(q, qd),
        )
        theirs = _mujoco_terms(model, data, site, task, q, qd)
        for k, (a, b) in enumerate(zip(ours, theirs, strict=True)):
            difference[k] = max(difference[k], np.abs(a - b).max())
            scale[k] = max(scale[k], np.abs(a).max())
    return difference, scale


@pytest.mark.parametrize("name", ARMS)
def test_mujoco_and_pinocchio_agree_at_random_poses(name):
    """Flange position, Jacobian, M(q) with armature, g(q) and C qd + g to round-off."""
    difference, scale = _max_differences(name, _model(name))
    # x [m], J [m/rad, 1], M [kg m^2], g and h [N m]: all to round-off of their scale.
    np.testing.assert_array_less(difference, 1e-12 * np.maximum(scale, 1.0))


PANDA6 = dataclasses.replace(
    ROBOTS["panda"],
    name="panda6",
    joints=ROBOTS["panda"].joints[:6],
    welded=(
        ("panda_finger_joint1", 0.03),
        ("panda_finger_joint2", 0.01),
        ("panda_joint7", 0.7),
    ),
    armature=(0.0,) * 6,
    home=(0.0, -0.785, 0.0, -2.356, 0.0, 1.571),
)
"""A 6-joint arm: the Panda with joint 7 welded at 0.7 rad (and its fingers opened)."""


def test_welding_at_a_position_matches_pinocchios_reduced_model():
    """Welded joints away from zero, a slide (the fingers, opened) and a hinge (panda_joint7,
    which leaves a 6-DoF arm): MuJoCo's fixed bodies against ``buildReducedModel``."""
    description = PANDA6
    arm = ArmModel(description)
    model = arm_spec(description, arm.q_home).compile()
    assert model.nv == 6
    data = mujoco.MjData(model)
    site, task = model.site(FLANGE_SITE).id, model.site(TASK_SITE).id
    rng = np.random.default_rng(5)
    for q in _random_poses(arm, 10, seed=4):
        qd = rng.normal(0.0, 1.0, 6)
        x, J, M, g, h = _mujoco_terms(model, data, site, task, q, qd)
        np.testing.assert_allclose(x, arm.ee_position(q), atol=1e-14)
        np.testing.assert_allclose(J, arm.jacobian(q), atol=1e-13)
        np.testing.assert_allclose(M, arm.mass_matrix(q), atol=1e-13)
        np.testing.assert_allclose(g, arm.gravity(q), atol=1e-11)
        np.testing.assert_allclose(h, arm.nonlinear_effects(q, qd), atol=1e-11)


@pytest.mark.parametrize("name", ARMS)
def test_the_mjcf_text_compiles_to_the_same_arm_to_six_digits(name):
    """What the scene attaches, the spec's ``to_xml``, is the same model to the 6 significant
    digits MuJoCo's writer keeps (it writes the compiled, diagonalised inertias)."""
    xml, assets = arm_mjcf_xml(ROBOTS[name], _arm(name).q_home)
    model = mujoco.MjModel.from_xml_string(xml, assets)
    difference, scale = _max_differences(name, model)
    np.testing.assert_array_less(difference, 1e-5 * np.maximum(scale, 1.0))
    assert model.nu == model.nv == _arm(name).n_joints


@pytest.mark.parametrize("name", ARMS)
def test_the_mjcf_text_parses_with_dm_control(name):
    from dm_control import mjcf

    xml, assets = arm_mjcf_xml(ROBOTS[name], _arm(name).q_home)
    root = mjcf.from_xml_string(xml, assets=assets)
    physics = mjcf.Physics.from_mjcf_model(root)
    assert physics.model.nv == _arm(name).n_joints
    assert physics.model.site(ROBOTS[name].ee_site).id >= 0


@pytest.mark.parametrize("name", ARMS)
def test_total_mass_is_pinocchios(name):
    """All links, those fixed to the world (the base) included: Pinocchio keeps those in the
    universe joint's inertia, and the welded fingers in the hand's."""
    description = ROBOTS[name]
    path = str(description.model.resolve())
    model = pin.buildModelFromUrdf(path) if description.is_urdf else pin.buildModelFromMJCF(path)
    total = sum(inertia.mass for inertia in model.inertias)
    assert mujoco.mj_getTotalmass(_model(name)) == pytest.approx(total, rel=1e-12)


@pytest.mark.parametrize("name", ARMS)
def test_joints_motors_limits_damping_and_home(name):
    description, arm, model = ROBOTS[name], _arm(name), _model(name)
    names = [model.joint(i).name for i in range(model.njnt)]
    assert names == list(description.joints) and model.nq == model.nv == arm.n_joints
    np.testing.assert_array_equal(model.jnt_range, np.column_stack([arm.q_min, arm.q_max]))
    np.testing.assert_array_equal(
        model.jnt_actfrcrange, np.column_stack([-arm.tau_max, arm.tau_max])
    )
    assert np.all(model.jnt_actfrclimited)
    # One torque motor per joint, in the description's order, gear 1.
    assert model.nu == arm.n_joints
    np.testing.assert_array_equal(model.actuator_trnid[:, 0], np.arange(arm.n_joints))
    np.testing.assert_array_equal(model.actuator_gear[:, 0], 1.0)
    np.testing.assert_array_equal(model.actuator_biastype, mujoco.mjtBias.mjBIAS_NONE)
    limited = model.actuator_ctrllimited.astype(bool)
    if description.is_urdf:
        assert limited.all()  # the URDF's effort, as ctrlrange
    np.testing.assert_array_equal(
        model.actuator_ctrlrange[limited], np.column_stack([-arm.tau_max, arm.tau_max])[limited]
    )
    np.testing.assert_array_equal(model.dof_damping, arm.damping)
    np.testing.assert_array_equal(model.dof_frictionloss, arm.friction)
    np.testing.assert_array_equal(model.dof_armature, arm.armature)
    np.testing.assert_array_equal(model.key(HOME_KEY).qpos, arm.q_home)


@pytest.mark.parametrize("name", ARMS)
def test_sites_sit_where_the_description_says(name):
    description, arm, model = ROBOTS[name], _arm(name), _model(name)
    task = model.site(TASK_SITE)
    assert model.body(int(task.bodyid[0])).name == description.base
    np.testing.assert_array_equal(task.pos, description.task_origin)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(HOME_KEY).id)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.site_xpos[task.id], arm.task_origin, atol=1e-15)
    if description.is_urdf:
        flange = model.site(FLANGE_SITE)
        assert model.body(int(flange.bodyid[0])).name == description.flange
        np.testing.assert_array_equal(flange.pos, 0.0)
        np.testing.assert_array_equal(flange.quat, [1.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("name", URDF_ARMS)
def test_links_on_fixed_joints_survive(name):
    """fusestatic off: every URDF link of the Pinocchio model is a MuJoCo body."""
    description, model = ROBOTS[name], _model(name)
    links = pin.buildModelFromUrdf(str(description.model.resolve()))
    urdf_links = {f.name for f in links.frames if f.type == pin.FrameType.BODY} - {"world"}
    bodies = {model.body(i).name for i in range(model.nbody)}
    assert urdf_links <= bodies
    raw = mujoco.MjSpec.from_file(str(description.model.resolve()))
    for joint, _ in description.welded:  # their links, fixed to the parent: no dof
        assert model.body(raw.joint(joint).parent.name).dofnum[0] == 0


@pytest.mark.parametrize("name", URDF_ARMS)
def test_srdf_pairs_become_the_contact_excludes(name):
    description, model = ROBOTS[name], _model(name)
    pairs = srdf_collision_pairs(description)
    assert pairs.disabled and not set(pairs.disabled) & set(pairs.checked)
    excluded = {
        tuple(
            sorted(
                (model.body(int(signature >> 16)).name, model.body(int(signature & 0xFFFF)).name)
            )
        )
        for signature in model.exclude_signature
    }
    assert excluded == set(pairs.disabled)


def _colliding_poses(model, poses):
    data = mujoco.MjData(model)
    count = 0
    for q in poses:
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        count += data.ncon > 0
    return count


@pytest.mark.parametrize("name", URDF_ARMS)
def test_srdf_excludes_remove_contacts_that_cannot_happen(name):
    """Without the excludes, links that touch by construction (the SRDF's "Adjacent" pairs,
    e.g. a link's mesh and its parent's at the joint) collide at most poses; with them the
    home posture is contact-free and no contact involves an excluded pair."""
    description, arm = ROBOTS[name], _arm(name)
    spec = arm_spec(description, arm.q_home)
    with_excludes = spec.compile()
    for exclude in list(spec.excludes):
        spec.delete(exclude)
    without = spec.compile()
    poses = _random_poses(arm, 200, seed=2)
    assert _colliding_poses(with_excludes, [arm.q_home]) == 0
    n_with, n_without = _colliding_poses(with_excludes, poses), _colliding_poses(without, poses)
    assert n_with < n_without
    disabled = set(srdf_collision_pairs(description).disabled)
    data = mujoco.MjData(with_excludes)
    for q in poses:
        data.qpos[:] = q
        mujoco.mj_forward(with_excludes, data)
        for contact in data.contact[: data.ncon]:
            bodies = with_excludes.geom_bodyid[contact.geom]
            pair = tuple(sorted(with_excludes.body(int(b)).name for b in bodies))
            assert pair not in disabled


TASK_PATH = [np.array([0.55, -0.2, z]) for z in np.linspace(-0.45, -0.176, 15)] + [
    np.array([0.55, y, -0.176]) for y in np.linspace(-0.2, 0.42, 32)
]
"""The transport's EE path in the task frame [m] (wam_mic.demos.synthetic's script: the hand
minus the 0.37 m handle span): the lift from (0.55, -0.2, -0.45) to x3 = -0.176, then the
carry along +x2 to x2 = 0.42."""


@pytest.mark.parametrize("name", ARMS)
def test_the_task_path_is_in_reach_with_the_home_orientation(name):
    arm = _arm(name)
    R_home = arm.ee_rotation(arm.q_home)
    q = arm.q_home
    for x in TASK_PATH:
        q = arm.inverse_kinematics(x, R_home, q_init=q, max_iter=500)
        assert np.all(q >= arm.q_min) and np.all(q <= arm.q_max)
        np.testing.assert_allclose(arm.ee_position(q), x, atol=1e-9)
        np.testing.assert_allclose(arm.ee_rotation(q), R_home, atol=1e-9)


def _step_response(name, compensate_dry_friction=True):
    """The flange's path [m], shape (1500, 3), under the UNIT_MASS law stepping its target by
    (0.03, -0.04, 0.05) m from home at 1 kHz for 1.5 s on the bare arm, and the unit mass's
    path under the same command (tests/test_controller.py's WAM test, for any arm); the law
    compensates the joints' dry friction, or not."""
    description = name if isinstance(name, RobotDescription) else ROBOTS[name]
    arm = ArmModel(description)
    spec = arm_spec(description, arm.q_home)
    model = spec.compile()
    data = mujoco.MjData(model)
    k_P, k_V, step = 60.0, 14.0, np.array([0.03, -0.04, 0.05])
    R_ref = arm.ee_rotation(arm.q_home)
    controller = ImpedanceController(
        arm.tau_max,
        arm.q_min,
        arm.q_max,
        arm.q_home,
        R_ref,
        ControllerConfig(mode=ControlMode.UNIT_MASS),
        joint_damping=arm.damping,
        joint_friction=arm.friction if compensate_dry_friction else None,
    )
    x0 = arm.ee_position(arm.q_home)
    command = ImpedanceCommand(
        x_des=x0 + step,
        xd_des=np.zeros(3),
        K_P=np.diag(np.full(3, k_P)),
        K_V=np.diag(np.full(3, k_V)),
        variance=np.ones(6),
        energy=np.ones(3),
    )
    mujoco.mj_resetDataKeyframe(model, data, model.key(HOME_KEY).id)
    model.opt.timestep = dt = 0.001
    n = 1500
    x_arm = np.empty((n, 3))
    for i in range(n):
        q, qd = data.qpos.copy(), data.qvel.copy()
        state = arm.state(q, qd)
        x_arm[i] = state.x
        data.ctrl[:] = controller.torques(q, qd, state, command).tau
        mujoco.mj_step(model, data)

    class Fixed:
        def __call__(self, query):
            return ImpedanceCommand.concatenate([command] * len(query))

    reference = simulate_pointmass(
        Fixed(), HandPlayback.held(np.zeros(3), (n - 1) * dt), dt=dt, x0=x0, xd0=np.zeros(3)
    )
    return x_arm, reference.x, x0 + step


@pytest.mark.parametrize("name", [n for n in ARMS if n not in DRY_FRICTION_ARMS])
def test_step_response_matches_the_unit_mass(name):
    """UNIT_MASS mode on the bare arm: the flange follows the double integrator of the
    learning core (Assumption 2), for the arm's rigid-body dynamics and viscous friction,
    which the law compensates."""
    x_arm, x_unit_mass, target = _step_response(name)
    assert np.max(np.abs(x_arm - x_unit_mass)) < 1e-3
    np.testing.assert_allclose(x_arm[-1], target, atol=2e-3)


def test_the_controller_drives_a_six_joint_arm_as_the_unit_mass():
    """The law for any number of joints: on a 6-joint arm (no redundancy, an empty null
    space) the flange follows the unit mass as on the 7-joint ones."""
    x_arm, x_unit_mass, target = _step_response(PANDA6)
    assert x_arm.shape == (1500, 3)
    assert np.max(np.abs(x_arm - x_unit_mass)) < 1e-3
    np.testing.assert_allclose(x_arm[-1], target, atol=2e-3)


@pytest.mark.parametrize("name", DRY_FRICTION_ARMS)
def test_dry_friction_compensation_brings_the_arm_nearer_the_unit_mass(name):
    """An arm with dry joint friction (the xArm7's URDF: 1 N m on every joint) cannot be the
    unit mass exactly: MuJoCo's frictionloss holds a joint until its torque exceeds F_c, and
    the compensation F_c tanh(qd / v_f) fades at rest, where a sign would chatter. With the
    compensation the flange stays nearer the unit mass's path than without, and reaches the
    target to within a millimetre."""
    x_arm, x_unit_mass, target = _step_response(name, compensate_dry_friction=True)
    x_raw, _, _ = _step_response(name, compensate_dry_friction=False)
    assert np.max(np.abs(x_arm - x_unit_mass)) < np.max(np.abs(x_raw - x_unit_mass))
    np.testing.assert_allclose(x_arm[-1], target, atol=1e-3)


@pytest.mark.parametrize("name", ARMS)
def test_robot_export_writes_one_mjcf_that_compiles(name, tmp_path):
    out = tmp_path / f"{name}.xml"
    assert main(["robot", "export", name, str(out)]) == 0
    model = mujoco.MjModel.from_xml_path(str(out))
    description = ROBOTS[name]
    assert [model.joint(i).name for i in range(model.njnt)] == list(description.joints)
    assert model.site(description.ee_site).id >= 0 and model.site(TASK_SITE).id >= 0
    assert model.nu == description.n_joints
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # nothing else written
    for i in range(model.nmesh):  # meshes by absolute path, the installed files
        assert model.mesh(i).name
    xml = out.read_text()
    assert "package://" not in xml


def test_robot_export_refuses_bad_input(tmp_path, capsys):
    assert main(["robot", "export", "kuka", str(tmp_path / "a.xml")]) == 2
    err = capsys.readouterr().err
    assert "kuka" in err and "panda" in err and len(err.strip().splitlines()) == 1
    folder = tmp_path / "folder.xml"
    folder.mkdir()
    assert main(["robot", "export", "panda", str(folder)]) == 2
    err = capsys.readouterr().err
    assert str(folder) in err and len(err.strip().splitlines()) == 1
    assert main(["robot", "export", "panda", str(tmp_path / "a.urdf")]) == 2
    assert "a.urdf" in capsys.readouterr().err
    under_a_file = tmp_path / "notes"
    under_a_file.write_text("mine")
    assert main(["robot", "export", "panda", str(under_a_file / "a.xml")]) == 2  # was exit 1
    err = capsys.readouterr().err
    assert f"{under_a_file} is a file, not a folder" in err and len(err.strip().splitlines()) == 1
    assert under_a_file.read_text() == "mine"
    assert sorted(tmp_path.iterdir()) == [folder, under_a_file] and list(folder.iterdir()) == []


@pytest.mark.parametrize("name", [n for n in ARMS if ROBOTS[n].is_urdf])
def test_the_scene_simulates_the_arm_pinocchio_models(name):
    """In the bag-carrying scene, the attached URDF arm (through dm_control, whose MJCF text
    MuJoCo's writer would round to 6 digits) has Pinocchio's M(q) and g(q) to round-off: the
    bag's and the hand's bodies hang on equalities, not on the arm's tree, so the arm's joint
    space is its own."""
    from wam_mic.sim.scene import SceneConfig, build_scene

    arm = _arm(name)
    scene = build_scene(SceneConfig(robot=name, human=False))
    model, data = scene.model, mujoco.MjData(scene.model)
    rng = np.random.default_rng(3)
    dofs = scene.dof_adr
    M = np.zeros((model.nv, model.nv))
    worst_M = worst_g = 0.0
    for q in rng.uniform(arm.q_min, arm.q_max, size=(20, arm.n_joints)):
        data.qpos[scene.qpos_adr] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, M)
        worst_M = max(worst_M, np.abs(M[np.ix_(dofs, dofs)] - arm.mass_matrix(q)).max())
        worst_g = max(worst_g, np.abs(data.qfrc_bias[dofs] - arm.gravity(q)).max())
    assert worst_M < 1e-12 and worst_g < 1e-11


def test_robot_export_keeps_an_existing_file_and_list_names_every_arm(tmp_path, capsys):
    out = tmp_path / "mine.xml"
    out.write_text("<mujoco/>")
    assert main(["robot", "export", "panda", str(out)]) == 2
    assert out.read_text() == "<mujoco/>"
    assert "exists; --force replaces it" in capsys.readouterr().err
    assert main(["robot", "export", "panda", str(out), "--force"]) == 0
    assert mujoco.MjModel.from_xml_path(str(out)).site("flange") is not None
    assert main(["robot", "list"]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in ROBOTS)


def test_the_compiled_law_equals_the_numpy_reference_on_a_six_joint_arm():
    """The kernel's loops run over the arm's joints, not a fixed 7: on the 6-joint arm, in
    both modes, with dry friction, its torques are the NumPy reference's to rounding."""
    from wam_mic.control.reference import reference_law

    arm = ArmModel(PANDA6)
    rng = np.random.default_rng(12)
    for mode in ControlMode:
        controller = ImpedanceController(
            arm.tau_max,
            arm.q_min,
            arm.q_max,
            arm.q_home,
            arm.ee_rotation(arm.q_home),
            ControllerConfig(mode=mode, payload_force=(0.5, -0.3, 1.5)),
            joint_damping=arm.damping,
            joint_friction=rng.uniform(0.1, 1.0, 6),
        )
        for q in _random_poses(arm, 10, seed=6):
            qd = rng.normal(0.0, 0.5, 6)
            state = arm.state(q, qd)
            command = ImpedanceCommand(
                x_des=state.x + rng.normal(0.0, 0.02, 3),
                xd_des=rng.normal(0.0, 0.1, 3),
                K_P=np.diag(rng.uniform(1.0, 200.0, 3)),
                K_V=np.diag(rng.uniform(1.0, 30.0, 3)),
            )
            out = controller.torques(q, qd, state, command)
            expected = reference_law(controller.parameters, q, qd, state, command)
            assert out.tau.shape == (6,)
            assert (out.fallback, out.saturated) == (expected.fallback, expected.saturated)
            for name in ("tau", "u", "wrench"):
                value, reference = getattr(out, name), getattr(expected, name)
                scale = max(1.0, np.abs(reference).max())
                np.testing.assert_allclose(value, reference, rtol=0, atol=1e-9 * scale)
