"""The unit-mass simulator against closed-form dynamics, and the paper's Sec. IV-B/C claims."""

import numpy as np
import pytest
import scipy.linalg

from wam_mic import ImpedanceCommand
from wam_mic.demos import DEMONSTRATED_POINT, bag_carrying_demonstration
from wam_mic.policy import UncertaintyAwarePolicy
from wam_mic.sim import ForcePulse, HandPlayback, simulate_pointmass


class FixedGains:
    """A policy that ignores its input: constant target and gains (a test double)."""

    def __init__(self, x_des, k_P, k_V):
        self.x_des, self.k_P, self.k_V = np.asarray(x_des, float), k_P, k_V

    def __call__(self, query):
        M = len(query)
        return ImpedanceCommand(
            x_des=np.tile(self.x_des, (M, 1)),
            xd_des=np.zeros((M, 3)),
            K_P=np.tile(np.diag(self.k_P), (M, 1, 1)),
            K_V=np.tile(np.diag(self.k_V), (M, 1, 1)),
            variance=np.ones((M, 6)),
            energy=np.ones((M, 3)),
        )


def _exact_response(k_P, k_V, e0, ed0, force, t):
    """Exact response of e'' = -k_P e - k_V e' + f per axis (matrix exponential)."""
    out = np.empty((len(t), 3))
    for i in range(3):
        A = np.array([[0.0, 1.0, 0.0], [-k_P[i], -k_V[i], force[i]], [0.0, 0.0, 0.0]])
        z0 = np.array([e0[i], ed0[i], 1.0])
        out[:, i] = [(scipy.linalg.expm(A * s) @ z0)[0] for s in t]
    return out


def test_step_response_matches_the_damped_oscillator():
    k_P, k_V = np.array([100.0, 40.0, 10.0]), np.array([20.0, 5.0, 8.0])
    x_des = np.array([0.1, -0.2, 0.3])
    hand = HandPlayback.held(np.zeros(3), 2.0)
    rollout = simulate_pointmass(FixedGains(x_des, k_P, k_V), hand, x0=np.zeros(3), xd0=np.zeros(3))
    t = rollout.time[::50]
    exact = x_des + _exact_response(k_P, k_V, -x_des, np.zeros(3), np.zeros(3), t)
    # The zero-order hold of the force over a 1 ms tick costs O(dt) in accuracy.
    np.testing.assert_allclose(rollout.x[::50], exact, atol=2e-3 * np.max(np.abs(x_des)))


def test_force_pulse_moves_the_mass_as_theory_says():
    k_P, k_V = np.array([50.0, 50.0, 50.0]), np.array([10.0, 10.0, 10.0])
    pulse = ForcePulse(start=0.5, duration=0.3, force=np.array([-50.0, 20.0, 0.0]))
    hand = HandPlayback.held(np.zeros(3), 1.5)
    rollout = simulate_pointmass(
        FixedGains(np.zeros(3), k_P, k_V), hand, perturbations=[pulse], x0=np.zeros(3)
    )
    assert np.all(rollout.x[rollout.time < 0.5] == 0.0)
    during = (rollout.time >= 0.5) & (rollout.time <= 0.8)
    exact = _exact_response(
        k_P, k_V, np.zeros(3), np.zeros(3), pulse.force, rollout.time[during] - 0.5
    )
    static_deflection = np.max(np.abs(pulse.force) / k_P)  # [m]
    np.testing.assert_allclose(rollout.x[during], exact, atol=2e-3 * static_deflection)
    acting = pulse.active(rollout.time)
    np.testing.assert_array_equal(rollout.f_ext[acting], np.tile(pulse.force, (acting.sum(), 1)))
    assert not np.any(rollout.f_ext[~acting])


@pytest.fixture(scope="module")
def reproduction():
    demo = bag_carrying_demonstration(seed=0)
    policy = UncertaintyAwarePolicy().fit(demo.hand, demo.x, demo.xd)
    rollout = simulate_pointmass(policy, HandPlayback(demo.time, demo.hand))
    return demo, policy, rollout


def test_reproduction_tracks_the_demonstration(reproduction):
    demo, _, rollout = reproduction
    x = np.stack([np.interp(demo.time, rollout.time, rollout.x[:, i]) for i in range(3)], 1)
    rms = np.sqrt(np.mean(np.sum((x - demo.x) ** 2, axis=1)))
    assert rms <= 5e-3


def test_stiffness_peaks_along_x3_in_the_lift_and_x2_in_the_carry(reproduction):
    """Sec. IV-B, Fig. 4: x3 stiffness peaks while lifting, x2 stiffness while carrying."""
    demo, _, rollout = reproduction
    speed = np.abs(demo.xd)
    lift = demo.time[speed[:, 2] > 0.2 * speed[:, 2].max()]
    carry = demo.time[speed[:, 1] > 0.2 * speed[:, 1].max()]
    assert lift.max() < carry.min()  # the demo lifts, then carries
    k_P = np.diagonal(rollout.command.K_P, axis1=1, axis2=2)
    t_x3, t_x2 = rollout.time[np.argmax(k_P[:, 2])], rollout.time[np.argmax(k_P[:, 1])]
    assert lift.min() <= t_x3 <= lift.max()
    assert carry.min() <= t_x2 <= carry.max()
    i3, i2 = np.argmax(k_P[:, 2]), np.argmax(k_P[:, 1])
    assert k_P[i3, 2] > 3.0 * max(k_P[i3, 0], k_P[i3, 1])
    assert k_P[i2, 1] > 3.0 * max(k_P[i2, 0], k_P[i2, 2])


def test_stiffness_falls_with_distance_to_the_demonstration(reproduction):
    """Sec. IV-C, Fig. 7: at p1, p2, p3 (0.1, 0.2, 0.5 m along -x1) stiffness does not grow,
    and at p3 it is the far-field prior of signal_variance, lambda_R, lambda_E and the mean."""
    demo, policy, _ = reproduction
    assert np.min(np.linalg.norm(demo.hand - DEMONSTRATED_POINT, axis=1)) <= 1e-15  # ulps of 1 m
    points = DEMONSTRATED_POINT - np.outer([0.1, 0.2, 0.5], [1.0, 0.0, 0.0])
    command = policy(points)
    k_P = np.diagonal(command.K_P, axis1=1, axis2=2)
    k_V = np.diagonal(command.K_V, axis1=1, axis2=2)
    assert np.all(np.diff(k_P, axis=0) <= 0.0)
    assert np.all(np.diff(k_V, axis=0) <= 0.0)
    p = policy.parameters
    # Far field: Q -> I / signal_variance; prior velocity 0 -> E -> lambda_E I.
    q, r = 1.0 / p.signal_variance, p.lambda_R / p.lambda_E
    np.testing.assert_allclose(k_P[2], np.sqrt(q / r), rtol=1e-2)
    np.testing.assert_allclose(k_V[2], np.sqrt(q / r + 2 * np.sqrt(q / r)), rtol=1e-2)
