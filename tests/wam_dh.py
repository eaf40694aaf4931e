"""The WAM's DH table as the tests' independent oracle (S1, libbarrett wam7w.conf)."""

import numpy as np

DH_ALPHA = np.pi * np.array([-0.5, 0.5, -0.5, 0.5, -0.5, 0.5, 0.0])  # [rad]
DH_A = np.array([0.0, 0.0, 0.045, -0.045, 0.0, 0.0, 0.0])  # [m]
DH_D = np.array([0.0, 0.0, 0.55, 0.0, 0.3, 0.0, 0.0609])  # [m]


def dh_frames(q: np.ndarray, T0: np.ndarray | None = None) -> list[np.ndarray]:
    """Poses of DH frames 1..7, each (4, 4), from DH frame 0's pose ``T0`` (identity by
    default): prod Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)."""
    T = np.eye(4) if T0 is None else T0
    frames = []
    for theta, d, a, alpha in zip(q, DH_D, DH_A, DH_ALPHA, strict=True):
        ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
        T = T @ np.array(
            [
                [ct, -st * ca, st * sa, a * ct],
                [st, ct * ca, -ct * sa, a * st],
                [0.0, sa, ca, d],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
        frames.append(T)
    return frames
