"""Impedance gains from LQR on the unit-mass double integrator (Eq. 1-4 of the paper)."""

from wam_mic.gains.lqr import (
    LQRSolution,
    double_integrator,
    lqr_gains,
    lqr_gains_diagonal,
    solve_lqr,
)

__all__ = [
    "LQRSolution",
    "double_integrator",
    "lqr_gains",
    "lqr_gains_diagonal",
    "solve_lqr",
]
