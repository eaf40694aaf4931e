"""The hand tracker's faults, and the guard that makes a lost tracker compliant."""

import re

import numpy as np
import pytest

from wam_mic.errors import InputError
from wam_mic.policy import ImpedanceCommand
from wam_mic.policy.tracking_loss import TrackingLossGuard
from wam_mic.sensing import Outlier, Tracker, Window

DT = 1e-3
TIME = np.arange(2001) * DT


def _path(t):
    t = np.asarray(t, dtype=float)
    return np.stack([np.sin(t), 0.1 * t, np.cos(2 * t)], axis=-1)


def test_a_perfect_tracker_is_the_true_hand():
    np.testing.assert_array_equal(Tracker().track(TIME, _path), _path(TIME))
    assert not Tracker().stochastic


def test_each_fault_does_what_it_says():
    tracker = Tracker(
        latency=0.05,
        dropouts=(Window(1.0, 0.2),),
        freezes=(Window(0.5, 0.1),),
        outliers=(Outlier(1.5, (0.5, 0.0, 0.0)),),
    )
    tracked = tracker.track(TIME, _path)
    late = _path(TIME - 0.05)
    dropped = (TIME >= 1.0) & (TIME < 1.2)
    frozen = (TIME >= 0.5) & (TIME < 0.6)
    jump = np.argmin(np.abs(TIME - 1.5))
    assert np.all(np.isnan(tracked[dropped])) and not np.any(np.isnan(tracked[~dropped]))
    np.testing.assert_array_equal(tracked[frozen], np.tile(late[np.argmax(frozen) - 1], (100, 1)))
    np.testing.assert_allclose(tracked[jump] - late[jump], [0.5, 0.0, 0.0], atol=1e-15)
    clean = ~(dropped | frozen)
    clean[jump] = False
    np.testing.assert_array_equal(tracked[clean], late[clean])


def test_noise_has_its_standard_deviation_and_follows_the_generator():
    tracker = Tracker(noise_std=5e-3)
    a = tracker.track(TIME, _path, np.random.default_rng(1))
    b = tracker.track(TIME, _path, np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    error = a - _path(TIME)
    # 6003 samples: the sample std is within 5 % of 5 mm with overwhelming probability.
    assert error.std() == pytest.approx(5e-3, rel=0.05)
    assert abs(error.mean()) < 5e-4
    with pytest.raises(ValueError, match="random generator"):
        tracker.track(TIME, _path)


def _command(k: float, x: float, n: int | None = None) -> ImpedanceCommand:
    shape = () if n is None else (n,)
    return ImpedanceCommand(
        x_des=np.full((*shape, 3), x),
        xd_des=np.full((*shape, 3), 0.1),
        K_P=np.broadcast_to(k * np.eye(3), (*shape, 3, 3)).copy(),
        K_V=np.broadcast_to(2 * k * np.eye(3), (*shape, 3, 3)).copy(),
        variance=np.full((*shape, 6), 1e-3),
        energy=np.full((*shape, 3), 0.01),
    )


class _Policy:
    """K_P = 100 I everywhere, x_des = the hand's first coordinate; records its inputs."""

    def __init__(self):
        self.seen = []

    def __call__(self, hand):
        hand = np.asarray(hand)
        self.seen.append(hand.copy())
        batch = _command(100.0, 0.0, len(hand) if hand.ndim == 2 else None)
        return ImpedanceCommand(
            x_des=np.broadcast_to(hand[..., :1], batch.x_des.shape).copy(),
            xd_des=batch.xd_des,
            K_P=batch.K_P,
            K_V=batch.K_V,
            variance=batch.variance,
            energy=batch.energy,
        )


def test_lost_tracker_holds_and_ramps_to_the_far_field_then_resumes():
    far = _command(0.1, 9.0)
    hand = np.tile([0.3, 0.0, 0.0], (1000, 1))
    hand[200:600] = np.nan  # 0.4 s lost
    policy = _Policy()
    guard = TrackingLossGuard(policy, far, loss_ramp=0.2, dt=DT)
    command = guard(hand)
    assert all(np.all(np.isfinite(seen)) for seen in policy.seen)
    assert guard.lost_ticks == 400
    k = command.K_P[:, 0, 0]
    lost = np.arange(200, 600)
    w = np.minimum(1.0, (lost - 199) * DT / 0.2)
    np.testing.assert_allclose(k[lost], (1 - w) * 100.0 + w * 0.1, rtol=1e-12)
    np.testing.assert_allclose(command.K_V[lost, 0, 0], (1 - w) * 200.0 + w * 0.2, rtol=1e-12)
    assert np.all(np.diff(k[lost]) <= 0.0) and k[599] == pytest.approx(0.1)
    np.testing.assert_array_equal(command.x_des[lost], np.full((400, 3), 0.3))  # held
    np.testing.assert_array_equal(command.xd_des[lost], np.zeros((400, 3)))  # at rest
    np.testing.assert_array_equal(k[600:], 100.0)  # resumed


def test_tick_by_tick_equals_batches():
    far = _command(0.1, 9.0)
    hand = np.random.default_rng(0).normal(size=(300, 3))
    hand[50:120] = np.nan
    hand[200, 1] = np.inf
    batch = TrackingLossGuard(_Policy(), far, loss_ramp=0.05, dt=DT)(hand)
    single = TrackingLossGuard(_Policy(), far, loss_ramp=0.05, dt=DT)
    ticks = ImpedanceCommand.concatenate([single(h) for h in hand])
    for name in ("x_des", "xd_des", "K_P", "K_V", "variance", "energy"):
        np.testing.assert_allclose(getattr(batch, name), getattr(ticks, name), rtol=1e-15)


def test_lost_from_the_start_holds_the_far_field_command():
    far = _command(0.1, 9.0)
    command = TrackingLossGuard(_Policy(), far, loss_ramp=0.0, dt=DT)(np.full(3, np.nan))
    np.testing.assert_array_equal(command.x_des, far.x_des)
    np.testing.assert_array_equal(command.K_P, far.K_P)


@pytest.mark.parametrize(
    ("faults", "says"),
    [
        (
            {"dropouts": (Window(1.0, 0.5), Window(1.2, 0.5))},
            "dropouts[1]: starts at 1.2 s, inside dropouts[0] [1, 1.5) s",
        ),
        (
            {"freezes": (Window(1.0, 0.5),), "dropouts": (Window(1.2, 0.5),)},
            "dropouts[0]: starts at 1.2 s, inside freezes[0] [1, 1.5) s",
        ),
    ],
)
def test_overlapping_faults_are_refused(faults, says):
    """Each fault's own account (its lost ticks, its hold) counts the ticks it covers: two
    at once would be counted twice (700 lost ticks in all, 500 + 500 by window)."""
    with pytest.raises(InputError, match=re.escape(says) + "; faults may not overlap"):
        Tracker(**faults)
    Tracker(dropouts=(Window(1.0, 0.5), Window(1.5, 0.5)))  # one after the other: fine
