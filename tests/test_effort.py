"""The human's effort beyond the paper: the led hand's path, and the force read at each hold."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from wam_mic.experiments import effort, load_scenario
from wam_mic.policy import ImpedanceCommand
from wam_mic.sim.log import TickLog
from wam_mic.sim.playback import HandPlayback


def test_a_led_hand_moves_at_constant_speed_then_holds():
    points = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.3, 0.0]])
    hand = HandPlayback.held_at_each(points, 2.0, ramp=1.0)
    t = np.array([0.0, 1.9, 2.0, 2.5, 3.0, 3.9, 4.25, 5.5, 6.0])
    expected = [
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        [0.05, 0.0, 0.0],
        [0.1, 0.0, 0.0],
        [0.1, 0.0, 0.0],
        [0.1, 0.075, 0.0],
        [0.1, 0.3, 0.0],
        [0.1, 0.3, 0.0],
    ]
    np.testing.assert_allclose(hand(t), expected, atol=1e-12)
    speed = np.linalg.norm(hand.velocity(t), axis=1)
    np.testing.assert_allclose(speed, [0, 0, 0.1, 0.1, 0, 0, 0.3, 0, 0], atol=1e-12)
    # Without a ramp it jumps, as the uncertainty scenario's hand does (no velocity).
    jumping = HandPlayback.held_at_each(points, 2.0)
    np.testing.assert_array_equal(jumping(np.array([1.99, 2.0])), points[:2])
    assert not np.any(jumping.velocity(t))


def test_the_force_at_each_hold_is_its_settled_mean_and_its_pull_along_the_probe():
    """A constructed log whose force is known at each hold: the mean over the last 0.5 s,
    its norm, and its component along the probe direction (-x1: a pull away from the
    demonstrations is +)."""
    scenario = effort.holding("uncertainty", "gp")
    time = np.arange(6001) * 1e-3
    force = np.zeros((len(time), 3))
    force[:, 2] = 1.5  # holding half the bag's weight throughout
    force[(time >= 1.5) & (time < 2.0), 0] = -2.0  # pulling towards -x1 at the end of p1
    force[(time >= 3.0) & (time < 3.5), 0] = -9.0  # a transient, before p2 settles
    zeros = np.zeros((len(time), 3))
    command = ImpedanceCommand(
        x_des=zeros,
        xd_des=zeros,
        K_P=np.zeros((len(time), 3, 3)),
        K_V=np.zeros((len(time), 3, 3)),
        variance=np.ones((len(time), 6)),
        energy=np.ones((len(time), 3)),
    )
    log = TickLog(
        time=time,
        hand=zeros,
        x=zeros,
        xd=zeros,
        command=command,
        u=zeros,
        f_ext=zeros,
        human_force=force,
    )
    p1, p2, p3 = effort.hold_forces(SimpleNamespace(scenario=scenario, log=log))
    assert p1["force_N"] == pytest.approx([-2.0, 0.0, 1.5])
    assert p1["magnitude_N"] == pytest.approx(2.5)
    assert p1["along_probe_N"] == pytest.approx(2.0)
    assert p2["force_N"] == pytest.approx([0.0, 0.0, 1.5]) and p2["along_probe_N"] == 0.0
    assert [p["distance_m"] for p in (p1, p2, p3)] == [0.1, 0.2, 0.5]


def test_the_effort_scenarios_hold_the_bag_and_lead_the_hand():
    for name in effort.SCENARIOS:
        for policy in effort.POLICIES:
            scenario = effort.holding(name, policy)
            assert scenario.plant.human_holds_bag and scenario.policy.kind == policy
    held = effort.holding("uncertainty", "gmm")
    assert held.hand.ramp == effort.RAMP and load_scenario("uncertainty").hand.ramp == 0.0


def test_the_table_command_answers_help_and_refuses_what_it_does_not_take(capsys):
    """``--help`` prints usage and runs nothing (it once ran the six simulations)."""
    with pytest.raises(SystemExit) as helped:
        effort.main(["--help"])
    assert helped.value.code == 0 and "6 WAM runs" in capsys.readouterr().out
    with pytest.raises(SystemExit) as refused:
        effort.main(["--bogus"])
    assert refused.value.code == 2 and "unrecognized arguments: --bogus" in capsys.readouterr().err
