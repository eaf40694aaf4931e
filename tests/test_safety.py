"""The gain shaper: its measured injected power, the gain filter, and the energy tank's
passivity on a parametrically pumped unit mass."""

import numpy as np
import pytest

from wam_mic import InputError
from wam_mic.policy import ImpedanceCommand
from wam_mic.safety import GainShaper, SafetyConfig, passivity

DT = 1e-3


def _command(k_P: float, k_V: float) -> ImpedanceCommand:
    return ImpedanceCommand(
        x_des=np.zeros(3),
        xd_des=np.zeros(3),
        K_P=k_P * np.eye(3),
        K_V=k_V * np.eye(3),
        variance=np.full(6, 1e-3),
        energy=np.full(3, 1e-4),
    )


def test_by_default_it_only_measures_the_injected_power():
    shaper = GainShaper(SafetyConfig(), DT, 3)
    e = np.array([0.1, 0.0, -0.2])
    first, second = _command(10.0, 1.0), _command(30.0, 1.0)
    assert shaper(first, e, np.zeros(3)) is first
    assert shaper(second, e, np.zeros(3)) is second
    # P = 0.5 e' dK/dt e = 0.5 * 20 * (0.01 + 0.04) / dt
    assert shaper.power[1] == pytest.approx(0.5 * 20.0 * 0.05 / DT, rel=1e-12)
    assert shaper.injected_energy() == pytest.approx(0.5 * 20.0 * 0.05, rel=1e-12)


def test_gain_filter_is_a_first_order_lag():
    tau = 0.05
    shaper = GainShaper(SafetyConfig(gain_filter_tau=tau), DT, 1000)
    shaper(_command(0.0, 0.0), np.zeros(3), np.zeros(3))
    k = [shaper(_command(100.0, 20.0), np.zeros(3), np.zeros(3)).K_P[0, 0] for _ in range(300)]
    t = DT * np.arange(1, 301)
    np.testing.assert_allclose(k, 100.0 * (1.0 - np.exp(-t / tau)), rtol=1e-12, atol=1e-12)


def _pumped(energy_tank: bool, seconds: float = 20.0):
    """A unit mass on one axis, K_P pumped at twice the natural frequency (parametric
    resonance), little damping: without a tank its energy grows without bound.

    Returns the storage ``V = 0.5 xd'xd + 0.5 x'K_P x`` at each tick, the shaper, and the
    integrator's own energy error accumulated to each tick: over one tick at constant gains
    the continuous closed loop loses exactly the dissipated ``int xd'K_V xd``; what the
    discrete step gains beyond that is the integration's, not the stiffness's.
    """
    k0, k_V = 25.0, 0.05
    omega = np.sqrt(k0)
    config = SafetyConfig(energy_tank=energy_tank, tank_capacity=0.01, tank_initial=0.01)
    n = round(seconds / DT)
    shaper = GainShaper(config, DT, n)
    x, xd = np.array([0.05, 0.0, 0.0]), np.zeros(3)
    storage, excess, ahead = np.empty(n), np.empty(n), np.empty(n)
    integration_error = 0.0
    for i in range(n):
        k = k0 * (1.0 + 0.5 * np.sin(2.0 * omega * i * DT))
        command = shaper(_command(k, k_V), x, xd)
        K_P, K_V = command.K_P, command.K_V
        storage[i] = 0.5 * xd @ xd + 0.5 * x @ K_P @ x
        excess[i] = integration_error
        # The tank is refilled with this tick's dissipation before the step dissipates it.
        ahead[i] = DT * xd @ K_V @ xd
        # Exact for one tick of constant acceleration, as the unit-mass simulation.
        a = -K_P @ x - K_V @ xd
        x_next, xd_next = x + DT * xd + 0.5 * DT**2 * a, xd + DT * a
        flow = 0.5 * xd_next @ xd_next + 0.5 * x_next @ K_P @ x_next - storage[i]
        integration_error += flow + DT * xd @ K_V @ xd
        x, xd = x_next, xd_next
    return storage, shaper, excess + ahead


def test_without_a_tank_the_pumped_stiffness_injects_energy():
    storage, shaper, _ = _pumped(False)
    assert storage[-1] > 20.0 * storage[0]
    assert shaper.injected_energy() > 1.0


def test_with_a_tank_the_energy_stays_bounded_by_what_the_tank_held():
    """V(t) = V(0) + (energy the stiffness injected) - (dissipated) + (integration error),
    and the tank lets the stiffness inject at most its first fill plus the recycled
    dissipation: V(t) <= V(0) + tank_initial + integration error (+ the current tick's
    dissipation, refilled a step ahead), at every tick."""
    storage, shaper, excess = _pumped(True)
    assert np.all(shaper.tank >= -1e-15)
    assert np.all(storage <= storage[0] + 0.01 + excess + 1e-12)
    assert storage[-1] < 2.0 * storage[0]  # against > 20x without the tank


def _random_run(n: int, seed: int = 0):
    """Full (non-diagonal) random stiffnesses, EE positions and commands of ``n`` ticks."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, 3, 3))
    K_P = 50.0 * (A @ np.swapaxes(A, 1, 2)) + 10.0 * np.eye(3)
    return rng.normal(0.0, 0.05, size=(n, 3)), rng.normal(0.0, 0.05, size=(n, 3)), K_P


@pytest.mark.parametrize("chunk", [7, 500, 1 << 15])
def test_an_inactive_shaper_measured_after_the_run_equals_it_tick_by_tick_bit_for_bit(
    chunk, monkeypatch
):
    # The loops skip an inactive shaper per tick and call measure() on the log instead, which
    # works through the ticks in chunks (some here shorter than the run, one not).
    monkeypatch.setattr(passivity, "_CHUNK", chunk)
    n = 500
    x, x_des, K_P = _random_run(n)
    by_tick, afterwards = GainShaper(SafetyConfig(), DT, n), GainShaper(SafetyConfig(), DT, n)
    for i in range(n):
        command = ImpedanceCommand(
            x_des=x_des[i],
            xd_des=np.zeros(3),
            K_P=K_P[i],
            K_V=np.eye(3),
            variance=np.ones(6),
            energy=np.ones(3),
        )
        assert by_tick(command, x[i], np.zeros(3)) is command
    afterwards.measure(x, x_des, K_P)
    np.testing.assert_array_equal(afterwards.power, by_tick.power)
    assert afterwards.injected_energy() == by_tick.injected_energy()
    assert afterwards.net_injected_energy() == by_tick.net_injected_energy()
    # The one formula, against the textbook quadratic form.
    e, dK = x[1:] - x_des[1:], K_P[1:] - K_P[:-1]
    expected = 0.5 * np.einsum("ni,nij,nj->n", e, dK, e) / DT
    np.testing.assert_allclose(by_tick.power[1:], expected, rtol=1e-12, atol=1e-9)
    assert by_tick.power[0] == 0.0


def test_measure_is_only_for_a_fresh_shaper_that_only_measures():
    x, x_des, K_P = _random_run(10)
    with pytest.raises(InputError, match="only measures"):
        GainShaper(SafetyConfig(gain_filter_tau=0.02), DT, 10).measure(x, x_des, K_P)
    with pytest.raises(InputError, match="shapes"):
        GainShaper(SafetyConfig(), DT, 11).measure(x, x_des, K_P)


def _spring(k: float) -> ImpedanceCommand:
    return ImpedanceCommand(
        x_des=np.zeros(3), xd_des=np.zeros(3), K_P=k * np.eye(3), K_V=2 * np.sqrt(k) * np.eye(3)
    )


@pytest.mark.parametrize("bad", ["x", "x_des"])
def test_a_tick_without_a_finite_state_neither_fills_the_tank_nor_lets_a_rise_through(bad):
    """min(capacity, level - NaN) is the capacity: an empty tank once refilled on a NaN
    position, and the next stiffness rise (1 -> 201 N/m at 10 cm: 1 J/kg) went through."""
    shaper = GainShaper(
        SafetyConfig(energy_tank=True, tank_capacity=1.0, tank_initial=0.0), 1e-3, 4
    )
    x, xd = np.array([0.1, 0.0, 0.0]), np.zeros(3)
    shaper(_spring(1.0), x, xd)
    nan = np.array([np.nan, 0.0, 0.0])
    broken = _spring(201.0)
    if bad == "x_des":
        broken = ImpedanceCommand(nan, broken.xd_des, broken.K_P, broken.K_V)
    held = shaper(broken, nan if bad == "x" else x, xd)
    np.testing.assert_array_equal(held.K_P, np.eye(3))  # the gains as they were
    assert shaper.level == 0.0 and shaper.tank[1] == 0.0
    after = shaper(_spring(201.0), x, xd)
    np.testing.assert_allclose(after.K_P, np.eye(3))  # the empty tank holds the rise
    assert shaper.level == 0.0


@pytest.mark.parametrize(
    ("make", "says"),
    [
        (lambda: GainShaper(SafetyConfig(), 0.0, 3), "dt: must be a finite number of seconds > 0"),
        (lambda: GainShaper(SafetyConfig(), -1e-3, 3), "dt: must be a finite number"),
        (lambda: GainShaper(SafetyConfig(), float("nan"), 3), "dt: must be a finite number"),
        (lambda: GainShaper(SafetyConfig(), 1e-3, -1), "n_ticks: must be an integer >= 0"),
        (lambda: SafetyConfig(energy_tank="no"), "energy_tank: must be true or false, got 'no'"),
        (lambda: SafetyConfig(gain_filter_tau="0.1"), "gain_filter_tau: must be a number"),
        (lambda: SafetyConfig(tank_initial=-1.0), "tank_initial: must be in [0, tank_capacity"),
        (lambda: SafetyConfig(tank_capacity=0.0), "tank_capacity: must be > 0 J/kg, got 0.0"),
    ],
)
def test_bad_settings_are_one_line_naming_the_field(make, says):
    with pytest.raises(InputError) as error:
        make()
    assert str(error.value).startswith(says) and "\n" not in str(error.value)
