"""Side-by-side timings, in one process: our solvers and policies against their baselines.

Run ``python -m wam_mic.experiments.benchmark``. Each line times two things on the same inputs
and reports the ratio; absolute times depend on the machine, ratios much less.

- Riccati: :func:`wam_mic.gains.lqr_gains` on full ``Q``, ``R`` (the Hamiltonian's stable
  subspace) against ``scipy.linalg.solve_continuous_are`` (Schur) plus the gain solve.
- Policy query: the proposed GP policy against the GMM/GMR baseline, one hand position at a
  time as in the 1 kHz loop, both fitted on the bundled demonstrations.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import scipy.linalg

from wam_mic.gains.lqr import double_integrator, lqr_gains


def _per_call(fn: Callable[[], object], repeats: int) -> float:
    """Best of five mean times of ``repeats`` calls, [s]."""
    best = np.inf
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeats):
            fn()
        best = min(best, (time.perf_counter() - start) / repeats)
    return best


def riccati(repeats: int = 300, seed: int = 0) -> tuple[float, float]:
    """Per-call time of our general LQR gains and of scipy's, [s], on one random full Q, R."""
    rng = np.random.default_rng(seed)
    M, N = rng.normal(size=(6, 6)), rng.normal(size=(3, 3))
    Q, R = M @ M.T + 0.6 * np.eye(6), N @ N.T + 0.3 * np.eye(3)
    A, B = double_integrator()

    def scipy_gains():
        P = scipy.linalg.solve_continuous_are(A, B, Q, R)
        return np.linalg.solve(R, B.T @ P)

    return _per_call(lambda: lqr_gains(Q, R), repeats), _per_call(scipy_gains, repeats)


def policy_queries(repeats: int = 200) -> tuple[float, float]:
    """Per-query time of the GP policy and of the GMR baseline, [s], on the transport data."""
    from wam_mic.demos.format import load_demonstration
    from wam_mic.experiments.run import gmm_policy, gp_policy
    from wam_mic.experiments.scenario import load_scenario

    scenario = load_scenario("gmm_comparison")
    demos = tuple(load_demonstration(p) for p in scenario.demonstration_paths())
    gp = gp_policy(scenario, demos)
    gmm = gmm_policy(scenario, demos, gp)
    hands = demos[0].hand
    index = iter(range(10**9))

    def query(policy):
        return lambda: policy(hands[next(index) % len(hands)])

    return _per_call(query(gp), repeats), _per_call(query(gmm), repeats)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args(argv)
    ours, scipy_time = riccati()
    print(
        f"Riccati, full Q and R:  ours {1e6 * ours:8.1f} us   scipy {1e6 * scipy_time:8.1f} us"
        f"   scipy / ours = {scipy_time / ours:.2f}"
    )
    gp, gmm = policy_queries()
    print(
        f"policy query:           GP   {1e6 * gp:8.1f} us   GMR   {1e6 * gmm:8.1f} us"
        f"   GMR / GP = {gmm / gp:.2f}"
    )


if __name__ == "__main__":
    main()
