"""The human's arm at the hand, as an impedance: :class:`HandImpedance` (no MuJoCo needed).

The scene (:func:`wam_mic.sim.scene.props.add_hand`) makes it a body of mass :attr:`mass`
tied to the human's intended hand by :attr:`stiffness` and :attr:`damping` along each axis,
a second-order endpoint model ``m xdd = K (x_intent - x) + B (v_intent - v) + f_bag``, as the
hand impedance of a maintained posture is measured (Mussa-Ivaldi, Hogan & Bizzi 1985,
J. Neurosci. 5(10):2732-2743, stiffness; Tsuji, Morasso, Goto & Ito 1995, Biol. Cybern.
72:475-485, stiffness, viscosity and inertia). Isotropic and constant: the measured stiffness
ellipses are anisotropic and grow with co-contraction, which the model does not follow.

Where the defaults come from (also in the README, "The human partner"):

- ``stiffness = 300 N/m``. Hand stiffness during maintained posture is "in the hundreds of
  N/m" (the two papers above, as the issue that introduced this model reads them). Their
  tables could not be read from the sources available to this project, so the default is a
  value within that range, not a number copied from either table; change it with the
  scenario's ``[human] stiffness``.
- ``damping = 15 N s/m``: ``0.05 s`` times the stiffness, the proportional damping of the
  arm model of Selen, Franklin & Wolpert 2009 (J. Neurosci. 29(40):12606-12616, Table 1,
  ``B = 0.05 K``); it is "some N s/m", as the papers above find.
- ``mass = 1.5 kg``: the forearm-and-hand segment's mass, 1.52 kg, of the same Table 1; the
  arm's effective mass at the hand depends on the posture and direction (Tsuji et al. 1995
  measure it), and this is one value of its order.

With these the free hand rings about its intent at ``sqrt(K / m)`` = 14 rad/s (2.25 Hz), its
damping ratio ``B / (2 sqrt(K m))`` = 0.35.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wam_mic.errors import InputError

MAX_HAND_OMEGA_DT = 0.2
"""Largest ``sqrt(stiffness / mass) * timestep`` of the hand's spring: MuJoCo's
``implicitfast`` integrates the damping implicitly but the spring (a position actuator)
explicitly, which is stable below 2 and within a few per cent of the true frequency below 0.2
(the defaults give 0.014 at 1 kHz)."""


@dataclass(frozen=True)
class HandImpedance:
    """The human arm's endpoint: a mass on a spring-damper to the intended hand (see the
    module for the model and the defaults' sources); the same along every world axis."""

    stiffness: float = 300.0
    """Endpoint stiffness [N/m]."""
    damping: float = 15.0
    """Endpoint damping [N s/m], relative to the intent's velocity."""
    mass: float = 1.5
    """Effective mass [kg] of the arm at the hand; its weight is the person's (compensated)."""

    def __post_init__(self) -> None:
        for name, positive in (("stiffness", True), ("damping", False), ("mass", True)):
            value = getattr(self, name)
            valid = isinstance(value, int | float) and not isinstance(value, bool)
            if not valid or not math.isfinite(value) or value < 0 or (positive and value == 0):
                bound = "> 0" if positive else ">= 0"
                raise InputError(f"human.{name}: must be a finite number {bound}, got {value!r}")

    @property
    def natural_frequency(self) -> float:
        """``sqrt(stiffness / mass)`` [rad/s]: how fast the free hand rings about its intent."""
        return math.sqrt(self.stiffness / self.mass)

    def transmissibility(self, frequency: float) -> float:
        """``|K + i w B| / |K - m w^2 + i w B|`` at ``frequency`` [Hz]: how much of the
        intent's motion at that frequency the free hand (no load) follows."""
        w = 2.0 * math.pi * frequency
        return abs(complex(self.stiffness, w * self.damping)) / abs(
            complex(self.stiffness - self.mass * w * w, w * self.damping)
        )

    def check_step(self, timestep: float) -> None:
        """Raise :class:`InputError` (naming ``human.stiffness`` and ``human.mass``, either of
        which may be the one set) if the spring rings too fast for ``timestep`` [s]:
        ``natural_frequency * timestep > MAX_HAND_OMEGA_DT``."""
        if self.natural_frequency * timestep > MAX_HAND_OMEGA_DT:
            raise InputError(
                f"human.stiffness, human.mass: sqrt(stiffness / mass) = sqrt({self.stiffness:.4g}"
                f" / {self.mass:.4g}) = {self.natural_frequency:.4g} rad/s is too fast for the "
                f"{timestep:g} s step (the spring is integrated explicitly: keep it below "
                f"{MAX_HAND_OMEGA_DT / timestep:.4g} rad/s: a softer hand or a heavier one)"
            )
