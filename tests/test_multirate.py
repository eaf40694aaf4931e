"""The policy at its own rate: queried every n-th tick, held (x_des advancing) in between."""

import dataclasses

import numpy as np
import pytest

from wam_mic import InputError
from wam_mic.experiments import load_scenario, run
from wam_mic.policy import ImpedanceCommand
from wam_mic.policy.multirate import SampledPolicy

DT = 1e-3


class _Counting:
    """x_des = the hand, xd_des = (1, 2, 3) m/s, K_P = the query's index; counts queries."""

    def __init__(self):
        self.queries = 0

    def __call__(self, query):
        hand = np.atleast_2d(query)
        index = self.queries + np.arange(len(hand), dtype=float)
        self.queries += len(hand)
        n = len(hand)
        command = ImpedanceCommand(
            x_des=hand.copy(),
            xd_des=np.tile([1.0, 2.0, 3.0], (n, 1)),
            K_P=index[:, None, None] * np.eye(3),
            K_V=np.tile(np.eye(3), (n, 1, 1)),
            variance=np.ones((n, 6)),
            energy=np.ones((n, 3)),
        )
        return command if np.ndim(query) == 2 else command[0]


def test_queries_every_nth_tick_and_extrapolates_x_des_with_xd_des():
    policy = _Counting()
    sampled = SampledPolicy(policy, every=10, dt=DT)
    hands = np.random.default_rng(0).normal(size=(35, 3))
    commands = [sampled(h) for h in hands]
    assert policy.queries == 4  # ticks 0, 10, 20, 30
    for n, command in enumerate(commands):
        k = 10 * (n // 10)
        np.testing.assert_allclose(
            command.x_des, hands[k] + np.array([1.0, 2.0, 3.0]) * (n - k) * DT
        )
        assert command.K_P[0, 0] == n // 10


def test_a_batch_equals_tick_by_tick_and_rate_one_is_the_policy():
    hands = np.random.default_rng(1).normal(size=(57, 3))
    single = SampledPolicy(_Counting(), every=7, dt=DT)
    ticks = ImpedanceCommand.concatenate([single(h) for h in hands])
    batched = SampledPolicy(_Counting(), every=7, dt=DT)
    batch = ImpedanceCommand.concatenate([batched(hands[:20]), batched(hands[20:])])
    for name in ("x_des", "xd_des", "K_P", "K_V"):
        np.testing.assert_allclose(getattr(batch, name), getattr(ticks, name), rtol=1e-15)
    every_tick = SampledPolicy(_Counting(), every=1, dt=DT)(hands)
    np.testing.assert_array_equal(every_tick.x_des, hands)
    with pytest.raises(InputError, match=r"policy\.rate"):
        SampledPolicy(_Counting(), every=0, dt=DT)


def test_at_100_hz_the_unit_mass_transport_keeps_claims_a_and_b(tmp_path):
    base = load_scenario("transport_unit_mass")
    result = run(dataclasses.replace(base, policy=dataclasses.replace(base.policy, rate=100.0)))
    assert result.summary["tracking"]["rms_position_m"]["norm"] <= 5e-3  # (a), as at 1 kHz
    demo = result.reference
    speed = np.abs(demo.xd)
    lift = demo.time[speed[:, 2] > 0.2 * speed[:, 2].max()]
    carry = demo.time[speed[:, 1] > 0.2 * speed[:, 1].max()]
    peaks = result.summary["gains"]["peak_time_s"]
    assert lift.min() <= peaks["x3"] <= lift.max() and carry.min() <= peaks["x2"] <= carry.max()
    bad = tmp_path / "bad.toml"
    bad.write_text("[policy]\nrate = 300.0\n")
    with pytest.raises(InputError, match=r"policy.rate: 300 Hz must divide the loop's 1000 Hz"):
        load_scenario(bad)
    coarse = tmp_path / "coarse.toml"  # a coarser tick, the rate left at its default
    coarse.write_text("[plant]\ndt = 0.002\n")
    with pytest.raises(
        InputError,
        match=r"policy.rate: 1000 Hz \(the default\) must divide the loop's 500 Hz \(1 / "
        r"plant.dt\); set policy.rate to 500 to query the policy every tick",
    ):
        load_scenario(coarse)
    coarse.write_text("[plant]\ndt = 0.002\n[policy]\nrate = 500.0\n")
    assert load_scenario(coarse).policy.rate == 500.0
