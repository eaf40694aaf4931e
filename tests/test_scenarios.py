"""Every bundled scenario runs headless, and the paper's claims hold on the simulated WAM."""

import numpy as np

from wam_mic.demos import DEMONSTRATED_POINT, load_demonstration
from wam_mic.demos.synthetic import BagCarryingScript
from wam_mic.sim.teaching import record_demonstration

AXES = ("x1", "x2", "x3")


def test_transport_on_the_wam_tracks_within_1cm_and_respects_torque_limits(scenario_run):
    """(a), and the WAM issue's reproduction: RMS position error <= 1 cm, no torque beyond a
    limit (the controller's demand never even reached one)."""
    result = scenario_run("transport")
    assert result.scenario.plant.kind == "wam"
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
    """(c), Fig. 5: during the lift x3 moves < 1/3 of x1 and x2; during the carry x2 < 1/3."""
    result = scenario_run("perturbation")
    first, second = (p["max_deviation_m"] for p in result.summary["perturbations"])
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
