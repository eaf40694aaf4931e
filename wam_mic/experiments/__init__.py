"""Experiments: scenarios (TOML), their runs, and the numbers that summarise them.

Each name is imported from its module when first used (:mod:`wam_mic._lazy`): reading a
scenario loads none of what running it needs.
"""

from typing import TYPE_CHECKING

from wam_mic._lazy import lazy_exports

if TYPE_CHECKING:
    from wam_mic.experiments.runner import RunResult, run, write_outputs
    from wam_mic.experiments.scenario import Scenario, bundled_scenarios, load_scenario

_LAZY = {
    "RunResult": "wam_mic.experiments.runner",
    "run": "wam_mic.experiments.runner",
    "write_outputs": "wam_mic.experiments.runner",
    "Scenario": "wam_mic.experiments.scenario",
    "bundled_scenarios": "wam_mic.experiments.scenario",
    "load_scenario": "wam_mic.experiments.scenario",
}

__all__ = ["RunResult", "Scenario", "bundled_scenarios", "load_scenario", "run", "write_outputs"]

__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
