"""Beyond the paper: how hard the human works with each policy (``python -m
wam_mic.experiments.effort``).

The paper argues that the uncertain robot becomes compliant; this measures what the person
feels of it, from the force the human's hand applies to the bag's handle
(:func:`wam_mic.experiments.metrics.human_effort`), with the proposed GP policy and with the
GMM/GMR baseline, in three bundled scenarios, the human holding the bag in each:

- ``transport``: the demonstrated carry;
- ``perturbation``: the same carry with its two pushes on the EE (its ``human_holds_bag``
  turned on: the scenario itself lets go, as the paper's Fig. 5);
- ``uncertainty``: the hand held at p1, p2, p3 (0.1, 0.2, 0.5 m from the demonstrations,
  2 s each; ``human_holds_bag`` turned on), moved from one to the next over the first
  :data:`RAMP` of each (the scenario itself jumps: a person leads a bag, a jump of the
  intent would yank it), where :func:`hold_forces` reads the force the human needs to keep
  the bag there once the hand has settled.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Sequence
from typing import Literal

from wam_mic.experiments import metrics
from wam_mic.experiments.runner import RunResult, run
from wam_mic.experiments.scenario import Scenario, load_scenario

SCENARIOS = ("transport", "perturbation", "uncertainty")
"""The bundled scenarios measured, each with the human holding the bag."""
POLICIES: tuple[Literal["gp", "gmm"], ...] = ("gp", "gmm")
RAMP = 1.0
"""[s]: the hand's move from one probe point to the next, 0.1 to 0.3 m/s."""
SETTLED = metrics.HOLD_SETTLED
"""[s]: the end of each hold over which :func:`hold_forces` averages."""


Policy = Literal["gp", "gmm"]


def holding(name: str, policy: Policy) -> Scenario:
    """Bundled scenario ``name``, the human holding the bag, driven by ``policy``
    (``"gp"`` or ``"gmm"``); the baseline probe off (the effort does not read it)."""
    scenario = load_scenario(name)
    return dataclasses.replace(
        scenario,
        plant=dataclasses.replace(scenario.plant, human_holds_bag=True),
        hand=dataclasses.replace(scenario.hand, ramp=RAMP if scenario.hand.kind == "hold" else 0.0),
        policy=dataclasses.replace(scenario.policy, kind=policy),
        uncertainty=dataclasses.replace(scenario.uncertainty, compare_baseline=False),
    )


def hold_forces(result: RunResult) -> list[dict]:
    """The force the human applies to the handle while holding the hand at each probe point
    (a ``hand.kind = "hold"`` run): :func:`wam_mic.experiments.metrics.hold_forces` of its
    log, over the last :data:`SETTLED` s of each hold; a run with the human holding the bag
    has them in its summary too (``human.holds``)."""
    scenario = result.scenario
    return metrics.hold_forces(
        result.log,
        scenario.hand.hold_duration,
        scenario.uncertainty.distances,
        scenario.uncertainty.direction,
        SETTLED,
    )


def measure(
    scenarios: Sequence[str] = SCENARIOS, policies: Sequence[Policy] = POLICIES
) -> list[dict]:
    """One row per scenario and policy: the summary's ``human`` numbers, and for a held
    hand the :func:`hold_forces`."""
    rows = []
    for name in scenarios:
        for policy in policies:
            result = run(holding(name, policy))
            effort = metrics.human_effort(result.log)
            row = {"scenario": name, "policy": policy, **(effort or {})}
            if result.scenario.hand.kind == "hold":
                row["holds"] = hold_forces(result)
            rows.append(row)
    return rows


def table(rows: Sequence[dict]) -> str:
    """``rows`` as the README's markdown table."""
    lines = [
        "| scenario | policy | force RMS [N] | force peak [N] | work, positive (net) [J] "
        "| held at p1, p2, p3: force, along the probe [N] |",
        "|---|---|---|---|---|---|",
    ]
    for row in rows:
        holds = "; ".join(
            f"{h['magnitude_N']:.2f}, {h['along_probe_N']:+.2f}" for h in row.get("holds", ())
        )
        lines.append(
            f"| `{row['scenario']}` | {row['policy'].upper()} | {row['force_rms_N']:.2f} "
            f"| {row['force_peak_N']:.2f} | {row['work_positive_J']:.3f} "
            f"({row['work_net_J']:.3f}) | {holds or '-'} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table (all three scenarios, both policies: 6 WAM runs); ``--help`` says
    so, and an argument it does not take is exit 2 (argparse), before any run."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m wam_mic.experiments.effort",
        description="How hard the human works with the GP policy and the GMM/GMR baseline: "
        f"a Markdown table of {len(SCENARIOS) * 2} WAM runs ({', '.join(SCENARIOS)}).",
    )
    parser.parse_args(argv)
    print(table(measure()))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
