"""Gains that vary in time, made safe: a first-order gain filter and an energy tank.

A stiffness that varies in time can inject energy. With the tracking error
``e = x - x_des`` and the unit-mass impedance's storage function
``V = 0.5 ed' ed + 0.5 e' K_P e``, the closed loop gives

    dV/dt = -ed' K_V ed + 0.5 e' (dK_P/dt) e + ed' F_ext,

so, beside the external port, only ``P_inj = 0.5 e' (dK_P/dt) e`` can add energy: when the
stiffness grows while the arm is displaced. (A varying ``x_des``, ``xd_des`` moves the storage
function's minimum, not the passivity of the impedance itself; Ferraguti et al., ICRA 2013.)

:class:`GainShaper` sits between the policy and the controller, one command per tick:

- ``gain_filter_tau`` > 0: ``K_P`` and ``K_V`` follow the policy's through a first-order
  low-pass filter (the exact discretisation ``K += (1 - exp(-dt / tau)) (K_policy - K)``), as
  franka_ros filters its impedance gains: tracker noise then no longer makes the stiffness
  jump from one tick to the next.
- ``energy_tank``: a tank (Ferraguti et al., ICRA 2013; Kronander & Billard, IEEE T-RO 2016)
  holds energy [J per unit mass] that the stiffness may inject. It starts at
  ``tank_initial`` and is refilled by the energy the damping dissipates,
  ``dt ed' K_V ed``, up to ``tank_capacity``; a stiffness increase that would inject more
  than the tank holds is scaled down to what it holds (at an empty tank, the stiffness may
  not rise while the arm is displaced). A decrease of stiffness gives its energy back. The
  energy injected into the arm is then bounded by the tank's initial level plus what the
  damping dissipated: the impedance stays passive.

Per tick the shaper records the power the varying stiffness injects [W per kg] and the tank's
level; the totals go into the run's summary.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from wam_mic.errors import InputError
from wam_mic.policy.command import ImpedanceCommand


def _real(value) -> bool:
    """Whether ``value`` is a real number (a bool is not one here)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


@dataclass(frozen=True)
class SafetyConfig:
    """Settings of :class:`GainShaper`; the defaults change nothing."""

    gain_filter_tau: float = 0.0
    """Time constant of the first-order filter on ``K_P`` and ``K_V``, [s]; 0: off."""
    energy_tank: bool = False
    """Bound the energy the varying stiffness injects by an energy tank."""
    tank_capacity: float = 0.05
    """The tank's largest level, [J per unit mass] (= [m^2/s^2])."""
    tank_initial: float = 0.05
    """The tank's level at the start, [J per unit mass]."""

    def __post_init__(self) -> None:
        """Raise :class:`~wam_mic.errors.InputError` naming the field unless
        ``gain_filter_tau >= 0`` and ``0 <= tank_initial <= tank_capacity``, ``tank_capacity
        > 0``, each of its type (``energy_tank`` a bool: the string ``"no"`` is true)."""
        if not isinstance(self.energy_tank, bool | np.bool_):
            raise InputError(f"energy_tank: must be true or false, got {self.energy_tank!r}")
        for name in ("gain_filter_tau", "tank_capacity", "tank_initial"):
            if not _real(getattr(self, name)):
                raise InputError(f"{name}: must be a number, got {getattr(self, name)!r}")
        if not self.gain_filter_tau >= 0:
            raise InputError(f"gain_filter_tau: must be >= 0 s, got {self.gain_filter_tau}")
        if not self.tank_capacity > 0:
            raise InputError(f"tank_capacity: must be > 0 J/kg, got {self.tank_capacity}")
        if not 0 <= self.tank_initial <= self.tank_capacity:
            raise InputError(
                f"tank_initial: must be in [0, tank_capacity = {self.tank_capacity:g}] J/kg, "
                f"got {self.tank_initial}"
            )


class GainShaper:
    """Filters and energy-bounds the gains of one command per tick (see the module).

    Args:
        config: what to apply.
        dt: tick, [s].
        n_ticks: ticks of the run (for the per-tick record).
    """

    def __init__(self, config: SafetyConfig, dt: float, n_ticks: int) -> None:
        if not (_real(dt) and math.isfinite(dt) and dt > 0):
            raise InputError(f"dt: must be a finite number of seconds > 0, got {dt!r}")
        if isinstance(n_ticks, bool) or not isinstance(n_ticks, int) or n_ticks < 0:
            raise InputError(f"n_ticks: must be an integer >= 0, got {n_ticks!r}")
        self.config = config
        self.dt = float(dt)
        tau = config.gain_filter_tau
        self._alpha = 1.0 - math.exp(-dt / tau) if tau > 0 else 1.0
        self._K_P: np.ndarray | None = None
        self._K_V: np.ndarray | None = None
        self.level = float(config.tank_initial)
        self.power = np.zeros(n_ticks)
        """Power the varying stiffness injects at each tick, shape (N,), [W/kg]."""
        self.tank = np.full(n_ticks, np.nan if not config.energy_tank else config.tank_initial)
        """The tank's level after each tick, shape (N,), [J/kg] (NaN without a tank)."""
        self._n = 0

    def branch(self) -> GainShaper:
        """An independent copy in the same state: its filtered gains, the tank's level, the
        ticks shaped so far and its records (copied), so that shaping on with either leaves
        the other as it was."""
        copy = GainShaper(self.config, self.dt, 0)
        copy._K_P = None if self._K_P is None else np.array(self._K_P)
        copy._K_V = None if self._K_V is None else np.array(self._K_V)
        copy.level, copy._n = self.level, self._n
        copy.power, copy.tank = self.power.copy(), self.tank.copy()
        return copy

    @property
    def active(self) -> bool:
        """Whether the shaper changes anything (else it only measures)."""
        return self.config.gain_filter_tau > 0 or self.config.energy_tank

    def __call__(
        self, command: ImpedanceCommand, x: np.ndarray, xd: np.ndarray
    ) -> ImpedanceCommand:
        """The command to apply at this tick, for the EE at ``x`` (3,) [m], ``xd`` (3,) [m/s]."""
        n, self._n = self._n, self._n + 1
        K_P, K_V = command.K_P, command.K_V
        if self._K_P is None:  # the first tick: nothing varied yet
            self._K_P, self._K_V = np.array(K_P), np.array(K_V)
            return command if not self.active else self._with(command)
        if not self.active:  # it only measures
            if n < len(self.power):
                self.power[n] = _injected(x - command.x_des, K_P - self._K_P) / self.dt
            self._K_P, self._K_V = K_P, K_V
            return command
        if self._alpha < 1.0:
            K_P = self._K_P + self._alpha * (K_P - self._K_P)
            K_V = self._K_V + self._alpha * (K_V - self._K_V)
        ed = xd - command.xd_des
        dK = K_P - self._K_P
        injected = _injected(x - command.x_des, dK)  # [J/kg] over this tick
        refill = self.dt * float(ed @ self._K_V @ ed)
        if not (math.isfinite(injected) and math.isfinite(refill)):
            # No energy to account (a state or a command not finite): the gains stay as they
            # were and the tank as it is; min(capacity, level - nan) would fill it.
            if self.config.energy_tank:
                self.tank[n] = self.level
            return self._with(command)
        if self.config.energy_tank:
            self.level = min(self.config.tank_capacity, self.level + refill)
            if injected > self.level:
                scale = max(self.level, 0.0) / injected
                K_P = self._K_P + scale * dK
                injected *= scale
            self.level = min(self.config.tank_capacity, self.level - injected)
            self.tank[n] = self.level
        if n < len(self.power):
            self.power[n] = injected / self.dt
        self._K_P, self._K_V = K_P, K_V
        return self._with(command)

    def measure(self, x: np.ndarray, x_des: np.ndarray, K_P: np.ndarray) -> None:
        """The record of an inactive shaper over a whole run at once, from its log: what
        calling it tick by tick records, bit for bit, in one vectorised pass.

        An inactive shaper returns every command unchanged, so a loop need not call it per
        tick; it calls this once after the run instead.

        Args:
            x: EE positions, shape (N, 3), [m], N the ticks of the run.
            x_des: the commands' desired positions, shape (N, 3), [m].
            K_P: the commands' stiffnesses, shape (N, 3, 3), [N/m per kg].

        Raises:
            InputError: the shaper is active (it must shape tick by tick), has already been
                called, or the shapes do not match its ticks.
        """
        n = len(self.power)
        if self.active or self._n:
            raise InputError("GainShaper.measure: only for a fresh shaper that only measures")
        if x.shape != (n, 3) or x_des.shape != (n, 3) or K_P.shape != (n, 3, 3):
            raise InputError(
                f"GainShaper.measure: expected shapes ({n}, 3), ({n}, 3), ({n}, 3, 3), got "
                f"{x.shape}, {x_des.shape}, {K_P.shape}"
            )
        if n == 0:
            return
        self.power[0] = 0.0
        # In chunks of ticks: the element-wise formula's temporaries stay bounded by the
        # chunk, not the run's length.
        for start in range(1, n, _CHUNK):
            ticks = slice(start, min(start + _CHUNK, n))
            previous = slice(start - 1, ticks.stop - 1)
            self.power[ticks] = (
                _injected(x[ticks] - x_des[ticks], K_P[ticks] - K_P[previous]) / self.dt
            )
        self._n = n
        self._K_P, self._K_V = np.array(K_P[-1]), None

    def _with(self, command: ImpedanceCommand) -> ImpedanceCommand:
        assert self._K_P is not None and self._K_V is not None  # set by the first tick
        return ImpedanceCommand(
            x_des=command.x_des,
            xd_des=command.xd_des,
            K_P=self._K_P,
            K_V=self._K_V,
            variance=command.variance,
            energy=command.energy,
        )

    def injected_energy(self) -> float:
        """Energy the varying stiffness injected over the run, [J/kg]: the integral of the
        positive part of the injected power (what rising stiffness put in)."""
        return float(np.sum(np.clip(self.power, 0.0, None)) * self.dt)

    def net_injected_energy(self) -> float:
        """The integral of the injected power, [J/kg]: what rising stiffness put in minus what
        falling stiffness took out. With the tank it is at most the tank's first fill plus the
        recycled dissipation."""
        return float(np.sum(self.power) * self.dt)


_CHUNK = 1 << 15
"""Ticks per chunk of :meth:`GainShaper.measure`."""


def _injected(e: np.ndarray, dK: np.ndarray):
    """``0.5 e' dK e``, [J/kg]: the energy a stiffness step ``dK`` injects at the error ``e``.

    One tick's (``e`` (3,), ``dK`` (3, 3)) in Python floats, cheaper at this size than NumPy
    calls; a batch's (``e`` (N, 3), ``dK`` (N, 3, 3)) in NumPy, element by element in the
    same order, so the two agree bit for bit (IEEE arithmetic either way, no fused operations).
    """
    if e.ndim == 1:
        (e0, e1, e2), r = e.tolist(), dK.tolist()
    else:
        e0, e1, e2 = e[:, 0], e[:, 1], e[:, 2]
        r = [[dK[:, i, j] for j in range(3)] for i in range(3)]
    f0 = r[0][0] * e0 + r[0][1] * e1 + r[0][2] * e2
    f1 = r[1][0] * e0 + r[1][1] * e1 + r[1][2] * e2
    f2 = r[2][0] * e0 + r[2][1] * e1 + r[2][2] * e2
    return 0.5 * (e0 * f0 + e1 * f1 + e2 * f2)
