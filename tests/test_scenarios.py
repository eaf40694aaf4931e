"""Every bundled scenario runs headless, and the paper's claims hold on the simulated WAM."""

import numpy as np
import pytest

from wam_mic.demos import DEMONSTRATED_POINT, load_demonstration
from wam_mic.demos.synthetic import BagCarryingScript
from wam_mic.sim.teaching import record_demonstration

AXES = ("x1", "x2", "x3")


def test_transport_on_the_wam_tracks_within_1cm_and_respects_torque_limits(scenario_run):
    """(a), and the WAM issue's reproduction: RMS position error <= 1 cm, no torque beyond a
    limit (the controller's demand never even reached one)."""
    result = scenario_run("transport")
    assert result.scenario.plant.kind == "arm" and result.scenario.plant.robot == "wam"
    assert result.summary["tracking"]["rms_position_m"]["norm"] <= 0.01
    log = result.log
    assert np.all(np.abs(log.tau) <= log.tau_max)
    assert not np.any(log.saturated)
    assert np.all(np.isfinite(log.q)) and np.all(np.isfinite(log.tau))
    torques = result.summary["torques"]
    assert torques["max_abs_Nm"] == np.max(np.abs(log.tau), axis=0).tolist()
    assert torques["saturated_fraction"] == 0.0


def test_stiffness_peaks_along_x3_in_the_lift_and_x2_in_the_carry(scenario_run):
    """(b), Sec. IV-B / Fig. 4."""
    result = scenario_run("transport")
    demo = result.reference
    speed = np.abs(demo.xd)
    lift = demo.time[speed[:, 2] > 0.2 * speed[:, 2].max()]
    carry = demo.time[speed[:, 1] > 0.2 * speed[:, 1].max()]
    peaks = result.summary["gains"]["peak_time_s"]
    assert lift.min() <= peaks["x3"] <= lift.max()
    assert carry.min() <= peaks["x2"] <= carry.max()


def test_perturbations_barely_move_the_stiff_direction(scenario_run):
    """(c), Fig. 5: in each push's response (its deviation from its own counterfactual over
    the push and the second after it), x3 moves < 1/3 of x1 and x2 during the lift, x2 < 1/3
    of x1 and x3 during the carry."""
    result = scenario_run("perturbation")
    first, second = (p["response_deviation_m"] for p in result.summary["perturbations"])
    assert first["x3"] < min(first["x1"], first["x2"]) / 3.0
    assert second["x2"] < min(second["x1"], second["x3"]) / 3.0
    assert np.all(np.abs(result.log.tau) <= result.log.tau_max)
    # The pushes were the paper's: [-50, -50, -50] N on the EE during each window.
    for pulse in result.scenario.perturbations:
        acting = (result.log.time >= pulse.start) & (result.log.time < pulse.start + pulse.duration)
        np.testing.assert_array_equal(
            result.log.f_ext[acting], [[-50.0, -50.0, -50.0]] * acting.sum()
        )


def _stiffness(points, policy):
    return np.array([[p["stiffness"][a] for a in AXES] for p in points[policy]])


def test_gp_stiffness_falls_with_distance(scenario_run):
    """(d), Sec. IV-C / Fig. 7: p1 >= p2 >= p3 in every axis, and the robot really was that
    soft while the hand was held at each point."""
    result = scenario_run("uncertainty")
    points = result.summary["uncertainty"]["points"]
    assert [p["distance_m"] for p in points["gp"]] == [0.1, 0.2, 0.5]
    k = _stiffness(points, "gp")
    assert np.all(np.diff(k, axis=0) <= 0.0)
    held = result.scenario.hand.hold_duration
    logged = np.diagonal(result.log.command.K_P, axis1=1, axis2=2)
    for i in range(3):
        at_point = (result.log.time >= i * held) & (result.log.time < (i + 1) * held)
        np.testing.assert_allclose(logged[at_point], np.tile(k[i], (at_point.sum(), 1)))


def test_gmm_stiffness_stays_high_away_from_the_data(scenario_run):
    """(e), Sec. IV-D / Fig. 7: the GMM's stiffness at p1, p2, p3 is within a factor 2 across
    the points and more than 10 times the GP's at p3."""
    result = scenario_run("gmm_comparison")
    points = result.summary["uncertainty"]["points"]
    gmm, gp = _stiffness(points, "gmm"), _stiffness(points, "gp")
    assert np.all(gmm.max(axis=0) <= 2.0 * gmm.min(axis=0))
    assert np.all(gmm > 10.0 * gp[2])
    assert result.policy.gmm.n_components == 4
    assert len(result.demonstrations) == 5


def test_the_unit_mass_scenario_runs(scenario_run):
    result = scenario_run("transport_unit_mass")
    assert result.log.q is None
    assert result.summary["tracking"]["rms_position_m"]["norm"] <= 5e-3


def test_bundled_demonstrations_regenerate_from_their_seeds(repo_root):
    """The bundled recording was made on another machine, where numpy's sin/exp and MuJoCo's
    sums round differently (measured between AVX2 and AVX-512 kernels: 1.1e-16 m in hand,
    4e-15 m in x, 2e-13 m/s in xd). The guided arm is a stable closed loop, so rounding does
    not grow over the 8 s: 1e-9 m and 1e-8 m/s absolute (a 1 kHz simulation resolves
    nothing near that) leave ample room and still catch any change to the recording."""
    bundled = load_demonstration(repo_root / "scenarios" / "data" / "transport_demo_1.npz")
    fresh = record_demonstration(1)
    np.testing.assert_array_equal(bundled.time, fresh.time)
    for name in ("hand", "x"):
        np.testing.assert_allclose(getattr(bundled, name), getattr(fresh, name), rtol=0, atol=1e-9)
    np.testing.assert_allclose(bundled.xd, fresh.xd, rtol=0, atol=1e-8)


def test_recording_is_bit_for_bit_on_one_machine():
    """Within one process the teaching simulation is deterministic to the last bit."""
    script = BagCarryingScript(duration=1.0)
    a, b = (record_demonstration(3, script=script) for _ in range(2))
    for name in ("time", "hand", "x", "xd"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_the_gp_demonstration_passes_the_papers_point(repo_root):
    demo = load_demonstration(repo_root / "scenarios" / "data" / "transport_demo_0.npz")
    assert np.min(np.linalg.norm(demo.hand - DEMONSTRATED_POINT, axis=1)) == 0.0


RIPPLE_WINDOW = 201
"""Ticks of the moving average the ripple is taken about (0.2 s at 1 kHz: its first null at
5 Hz, so the carry's motion, below 2 Hz, stays in the average)."""


def _ripple(values: np.ndarray) -> np.ndarray:
    """``values`` (N, k) less their centred 201-tick moving average, the edges dropped."""
    kernel = np.ones(RIPPLE_WINDOW) / RIPPLE_WINDOW
    average = np.stack([np.convolve(v, kernel, mode="valid") for v in values.T], axis=1)
    half = RIPPLE_WINDOW // 2
    return values[half:-half] - average


def _amplitude(values: np.ndarray, dt: float, low: float, high: float) -> np.ndarray:
    """Largest sinusoid amplitude per column of ``values`` (N, k) in ``[low, high]`` Hz
    (Hann window; a sinusoid of amplitude a on a bin reads a)."""
    window = np.hanning(len(values))[:, None]
    spectrum = 2.0 * np.abs(np.fft.rfft(values * window, axis=0)) / window.sum()
    f = np.fft.rfftfreq(len(values), dt)
    return spectrum[(f >= low) & (f <= high)].max(axis=0)


def _tremor(result, axis: int = 0) -> tuple[float, float]:
    """Frequency [Hz] and velocity amplitude [m/s] of the played-back hand's tremor along
    ``axis``: the script's, for the seed the demonstration was recorded with."""
    from wam_mic.demos.synthetic import BagCarryingScript, scripted_motion

    seed = int(result.reference.meta.split("seed=")[1].split(")")[0])
    f = float(scripted_motion(seed).tremor_freq[axis])
    return f, 2.0 * np.pi * f * BagCarryingScript().tremor


def test_transport_has_no_ripple_at_the_hands_tremor(scenario_run):
    """Issue 20: the 11.7 Hz vibration is gone. The played-back hand trembles at 11.7 Hz along
    x1 (0.3 mm, 22 mm/s); a rigid hand forced that onto the flange through the bag's span
    (see the next test). The compliant hand passes to the bag only the fraction the
    hand's spring-damper transmits at that frequency, |K + i w B| / |K - m w^2 + i w B| = 0.14
    (the free hand's; the bag's load only lowers it here): the flange's x1 velocity at the
    tremor is bounded by that times the tremor's velocity, and every ripple stays within the
    issue's bounds."""
    result = scenario_run("transport")
    log = result.log
    dt = float(log.time[1] - log.time[0])
    joints, ee = _ripple(log.qd), _ripple(log.xd)
    assert np.all(np.sqrt(np.mean(joints**2, axis=0)) <= 0.03)  # [rad/s] every joint
    assert np.all(np.sqrt(np.mean(ee**2, axis=0)) <= 4e-3)  # [m/s] every axis
    f, v_tremor = _tremor(result)
    assert 11.5 < f < 12.0
    transmitted = result.scene.config.hand_impedance.transmissibility(f)
    near = _amplitude(ee, dt, f - 1.0, f + 1.0)
    assert near[0] <= transmitted * v_tremor
    assert np.all(_amplitude(joints, dt, 10.0, 14.0) <= 0.02)  # [rad/s], every joint


def test_a_rigid_hand_forces_its_tremor_onto_the_flange(scenario_run):
    """The physical reason, checked: with the rigid (mocap) hand of before, the flange moves
    with the hand's tremor along the bag's span (x1), at its frequency, with most of its
    velocity; the compliant hand's flange carries a fraction of it."""
    import dataclasses

    from wam_mic.experiments import run
    from wam_mic.experiments.scenario import HumanConfig

    compliant = scenario_run("transport")
    scenario = compliant.scenario
    rigid = run(
        dataclasses.replace(
            scenario,
            duration=3.0,
            human=HumanConfig(stiffness="rigid"),
            uncertainty=dataclasses.replace(scenario.uncertainty, compare_baseline=False),
        )
    )
    f, v_tremor = _tremor(compliant)
    dt = float(rigid.log.time[1] - rigid.log.time[0])
    ticks = len(rigid.log)
    forced = _amplitude(_ripple(rigid.log.xd), dt, f - 1.0, f + 1.0)[0]
    filtered = _amplitude(_ripple(compliant.log.xd[:ticks]), dt, f - 1.0, f + 1.0)[0]
    assert forced > 0.5 * v_tremor
    assert filtered < 0.25 * forced


def test_the_human_force_is_what_the_hands_dynamics_give(scenario_run):
    """MuJoCo's constraint force on the handle (efc_force, logged) against the hand's own
    equation of motion from the logged hand: m a = K (x_i - x) + B (v_i - v) - F. The
    integrator is semi-implicit (v_{n+1} = v_n + a_n dt, x_{n+1} = x_n + v_{n+1} dt) and
    implicit in the damping (the damper acts on v_{n+1}), so with finite differences of the
    logged grip the two agree to round-off."""
    from wam_mic.sim.playback import HandPlayback

    result = scenario_run("transport")
    log, impedance = result.log, result.scene.config.hand_impedance
    dt = float(log.time[1] - log.time[0])
    x = log.hand_grip
    v_next = np.diff(x, axis=0) / dt  # v_{n+1}, n = 0 .. N-2
    a = np.diff(v_next, axis=0) / dt  # a_n, n = 1 .. N-2
    intent = HandPlayback(result.reference.time, result.reference.hand)
    v_intent = intent.velocity(log.time)
    n = slice(1, len(log) - 1)
    spring = impedance.stiffness * (log.hand[n] - x[n])
    damper = impedance.damping * (v_intent[n] - v_next[1:])
    np.testing.assert_allclose(
        log.human_force[n], spring + damper - impedance.mass * a, rtol=0, atol=1e-6
    )
    # Its power uses the handle's velocity, which the grip constraint keeps the hand's.
    np.testing.assert_allclose(log.handle_velocity[1:], v_next, rtol=0, atol=2e-3)
    # Energy: the bag starts and ends at rest and the two grips share its weight, so the
    # human's net work is about half the potential energy the lift gave it (the rest is the
    # robot's; the bag's joint damping and the grips' sideways pulls take a few per cent).
    human = result.summary["human"]
    lift = log.bag_pose[-1, 2] - log.bag_pose[0, 2]
    potential = result.scene.bag_mass * 9.81 * lift
    assert human["work_net_J"] == pytest.approx(0.5 * potential, rel=0.1)
    assert human["work_net_J"] <= human["work_positive_J"]


def _assert_transport_claims(result) -> None:
    """(a) the transport tracks within 1 cm, unsaturated, within the torque limits; (b) its
    stiffness peaks along x3 in the lift and along x2 in the carry (where the demonstrated
    speed along that axis exceeds a fifth of its peak)."""
    assert result.summary["tracking"]["rms_position_m"]["norm"] <= 0.01  # (a)
    assert not np.any(result.log.saturated)
    assert np.all(np.abs(result.log.tau) <= result.log.tau_max)
    demo = result.reference
    speed = np.abs(demo.xd)
    lift = demo.time[speed[:, 2] > 0.2 * speed[:, 2].max()]
    carry = demo.time[speed[:, 1] > 0.2 * speed[:, 1].max()]
    peaks = result.summary["gains"]["peak_time_s"]
    assert lift.min() <= peaks["x3"] <= lift.max()  # (b)
    assert carry.min() <= peaks["x2"] <= carry.max()


def _assert_push_claims(summary) -> None:
    """(c) each push's response (against its own counterfactual) moves the stiff direction
    less than a third of the soft ones: x3 in the lift, x2 in the carry."""
    first, second = (p["response_deviation_m"] for p in summary["perturbations"])
    assert first["x3"] < min(first["x1"], first["x2"]) / 3.0
    assert second["x2"] < min(second["x1"], second["x3"]) / 3.0


def _assert_probe_claims(k_gp: np.ndarray, k_gmm: np.ndarray) -> None:
    """(d) the GP's stiffness falls from p1 to p3 on every axis; (e) the GMM's stays within a
    factor 2 across the points and above 10 times the GP's at p3. Shapes (3 points, 3 axes)."""
    assert np.all(np.diff(k_gp, axis=0) <= 0.0)
    assert np.all(k_gmm.max(axis=0) <= 2.0 * k_gmm.min(axis=0))
    assert np.all(k_gmm > 10.0 * k_gp[2])


def _on_demonstration(name: str, index: int):
    """Bundled scenario ``name`` with demonstration ``index`` first: the GP's, played back."""
    import dataclasses

    from wam_mic.experiments import load_scenario

    scenario = load_scenario(name)
    files = scenario.demonstrations.files
    order = (files[index], *(f for i, f in enumerate(files) if i != index))
    return dataclasses.replace(
        scenario,
        demonstrations=dataclasses.replace(scenario.demonstrations, files=order),
        uncertainty=dataclasses.replace(scenario.uncertainty, compare_baseline=False),
    )


_EXPERIMENTS = {
    "wam": ("transport", "perturbation", "gmm_comparison"),
    "panda": ("panda_transport", "panda_perturbation", "panda_uncertainty"),
}
"""Each arm's transport, perturbation, and a scenario that fits the GMM on all five."""


@pytest.mark.parametrize("index", [1, 2, 3, 4])
@pytest.mark.parametrize("arm", sorted(_EXPERIMENTS))
def test_the_claims_hold_on_every_bundled_demonstration(arm, index):
    """(a)-(e) with each other bundled demonstration of the arm as the GP's (demonstration
    0's are the tests above): the transport tracks within 1 cm unsaturated and peaks its
    stiffness in the lift (x3) and the carry (x2); each push's response barely moves the stiff
    direction; the GP's stiffness falls from p1 to p3 while the GMM's (all five) stays high.
    The probes are the fitted policies' own gains, as the runs' summaries give them."""
    transport_name, perturbation_name, probed_name = _EXPERIMENTS[arm]
    import dataclasses

    from wam_mic.demos import load_demonstration
    from wam_mic.experiments import metrics, run
    from wam_mic.experiments.runner import gmm_policy, gp_policy, probe_points

    # No unperturbed twins: no claim reads one (each push is read against its own
    # counterfactual), and the summary is the same without (test_frontier.py checks that).
    transport = run(_on_demonstration(transport_name, index), unperturbed=False)
    _assert_transport_claims(transport)  # (a), (b)

    perturbation = _on_demonstration(perturbation_name, index)
    pushed = run(  # the carry's push + 1.05 s
        dataclasses.replace(perturbation, duration=6.6), unperturbed=False
    )
    _assert_push_claims(pushed.summary)  # (c)

    scenario = _on_demonstration(probed_name, index)
    demos = tuple(load_demonstration(p) for p in scenario.demonstration_paths())
    gp = gp_policy(scenario, demos)
    gmm = gmm_policy(scenario, demos, gp)
    points, distances = probe_points(scenario), scenario.uncertainty.distances
    k_gp = np.array(
        [[p["stiffness"][a] for a in AXES] for p in metrics.probe_gains(gp, points, distances)]
    )
    k_gmm = np.array(
        [[p["stiffness"][a] for a in AXES] for p in metrics.probe_gains(gmm, points, distances)]
    )
    _assert_probe_claims(k_gp, k_gmm)  # (d), (e)


def _readme_results(repo_root) -> list[tuple[str, str, list[str]]]:
    """README's results table: (scenario, quantity, its numbers as written, not the axis
    names' digits such as x1's), so that each is compared to the precision it is printed
    with."""
    import re

    rows = []
    scenario = ""
    text = (repo_root / "README.md").read_text(encoding="utf-8")
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or cells[0] == "scenario" or set(cells[0]) == {"-"}:
            continue
        scenario = cells[0].split("`")[1] if cells[0] else scenario
        rows.append((scenario, cells[1], re.findall(r"(?<![\w.])\d+\.?\d*", cells[2])))
    return rows


def _agrees(written: str, value: float) -> bool:
    """``value`` rounds to ``written``, give or take one unit of its last digit (a value at a
    rounding boundary may print either way on another CPU)."""
    decimals = len(written.partition(".")[2])
    return abs(float(written) - value) <= 10.0**-decimals * (1 + 1e-9)


def test_the_readme_results_are_those_of_todays_runs(scenario_run, repo_root):
    """The README's results table against the runs themselves, each number to the
    precision it is written with: a change that moves a result fails here until the README
    says it."""
    rows = _readme_results(repo_root)
    checks: list[tuple[str, str, float]] = []

    def expect(scenario: str, quantity: str, values, positions=None) -> None:
        (written,) = [n for s, q, n in rows if s == scenario and q.startswith(quantity)]
        chosen = written if positions is None else [written[i] for i in positions]
        assert len(chosen) >= len(values), (scenario, quantity, written)
        checks.extend(
            (f"{scenario}: {quantity}", w, v) for w, v in zip(chosen, values, strict=False)
        )

    s = scenario_run("transport").summary
    rms = s["tracking"]["rms_position_m"]
    expect("transport", "RMS position error", [1e3 * rms[k] for k in ("norm", "x1", "x2", "x3")])
    peak, at = s["gains"]["max_stiffness"], s["gains"]["peak_time_s"]
    expect("transport", "peak x3 stiffness", [peak["x3"], at["x3"], peak["x2"], at["x2"]])
    human = s["human"]
    expect(
        "transport",
        "the human's force",
        [
            human["force_rms_N"],
            human["force_peak_N"],
            human["work_positive_J"],
            human["work_net_J"],
        ],
        positions=[0, 1, 3, 4],  # the third is half the bag's weight, for comparison
    )
    rms = scenario_run("transport_unit_mass").summary["tracking"]["rms_position_m"]
    expect("transport_unit_mass", "RMS position error", [1e3 * rms["norm"]])
    lift, carry = scenario_run("perturbation").summary["perturbations"]
    axes = ("x1", "x2", "x3")
    expect("perturbation", "push during the lift", [1e3 * lift["max_deviation_m"][a] for a in axes])
    expect(
        "perturbation",
        "push during the carry",
        [1e3 * carry[key][a] for key in ("max_deviation_m", "response_deviation_m") for a in axes],
    )
    points = scenario_run("uncertainty").summary["uncertainty"]["points"]
    expect("uncertainty", "GP x2 stiffness", [p["stiffness"]["x2"] for p in points["gp"]])
    expect("uncertainty", "GMM x2 stiffness", [p["stiffness"]["x2"] for p in points["gmm"]])
    rms = scenario_run("gmm_comparison").summary["tracking"]["rms_position_m"]
    expect("gmm_comparison", "the baseline's RMS", [1e3 * rms["norm"]])
    rms = scenario_run("panda_transport").summary["tracking"]["rms_position_m"]
    expect("panda_transport", "RMS position error", [1e3 * rms["norm"]])
    wrong = [(q, w, round(v, 6)) for q, w, v in checks if not _agrees(w, v)]
    assert len(checks) == 30 and not wrong, f"README.md differs from today's runs: {wrong}"


def test_the_claims_hold_on_the_panda(scenario_run):
    """(a)-(e) on the Franka Panda (example-robot-data's URDF, built at run time), with its own
    five demonstrations, taught in its scene: the transport tracks within 1 cm unsaturated,
    its stiffness peaks in the lift (x3) and the carry (x2), each push's response barely moves
    the stiff direction, the GP's stiffness falls from p1 to p3, the GMM's stays high."""
    transport = scenario_run("panda_transport")
    assert transport.scenario.plant.robot == "panda"
    np.testing.assert_array_equal(transport.log.tau_max, [87.0] * 4 + [12.0] * 3)
    _assert_transport_claims(transport)
    _assert_push_claims(scenario_run("panda_perturbation").summary)
    points = scenario_run("panda_uncertainty").summary["uncertainty"]["points"]
    _assert_probe_claims(_stiffness(points, "gp"), _stiffness(points, "gmm"))


@pytest.mark.parametrize("robot", ["panda", "xarm7"])
def test_the_other_arms_demonstrations_regenerate_from_their_seeds(repo_root, robot):
    """An arm's bundled demonstration 2 is the kinesthetic teaching of seed 2 in its own
    scene, to the tolerances of the WAM's test above (made on another machine)."""
    from wam_mic.sim.scene import SceneConfig, build_scene

    bundled = load_demonstration(repo_root / "scenarios" / "data" / f"{robot}_demo_2.npz")
    scene = build_scene(SceneConfig(robot=robot, hand_impedance=None))
    fresh = record_demonstration(2, scene=scene)
    np.testing.assert_array_equal(bundled.time, fresh.time)
    for name in ("hand", "x"):
        np.testing.assert_allclose(getattr(bundled, name), getattr(fresh, name), rtol=0, atol=1e-9)
    np.testing.assert_allclose(bundled.xd, fresh.xd, rtol=0, atol=1e-8)


def test_the_xarm7_transports_the_bag_with_claims_a_and_b(scenario_run):
    """The third arm, by name through the same path: the xArm7 (example-robot-data's URDF,
    its dry friction compensated) tracks its own taught transport within 1 cm unsaturated
    (a), and its stiffness peaks along x3 in the lift and along x2 in the carry (b)."""
    result = scenario_run("xarm7_transport")
    assert result.scenario.plant.robot == "xarm7" and result.summary["status"] == "ok"
    _assert_transport_claims(result)


@pytest.mark.parametrize("name", ["transport", "panda_transport"])
def test_impedance_compensation_is_stable_on_the_arm(name):
    """``compensation = "impedance"`` applies ``u`` as a plain force; its orientation gains
    must respect the wrist's small inertia. With the unit-mass numbers as plain N m/rad the
    torques flipped between their limits on every tick from the 3rd ms (999 of 1000 ticks
    saturated on the WAM) while the status said ok."""
    import dataclasses

    from wam_mic.experiments import load_scenario, run

    scenario = load_scenario(name)
    plant = dataclasses.replace(scenario.plant, compensation="impedance")
    result = run(dataclasses.replace(scenario, plant=plant, duration=1.0), unperturbed=False)
    assert result.summary["status"] == "ok", result.summary["status_reasons"]
    assert result.summary["limits"]["saturated_fraction"] == 0.0
    tau = result.log.tau
    flips = np.mean(np.diff(np.sign(tau), axis=0) != 0.0, axis=0)  # per joint, per tick
    assert np.all(flips < 0.05), flips  # a chattering joint flips on every tick
    assert result.summary["tracking"]["rms_position_m"]["norm"] < 0.02
