"""A sweep's runs as found on disk: each run folder's ``summary.json`` and ``variant.json``,
and how the inputs a run recorded differ from the inputs now."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def read_summary(run_dir: Path) -> dict[str, Any] | None:
    """``run_dir/summary.json``, or ``None`` when missing or incomplete."""
    return _read_json(run_dir / "summary.json")


def read_facts(run_dir: Path) -> dict[str, Any] | None:
    """``run_dir/variant.json``, or ``None`` when missing or incomplete."""
    return _read_json(run_dir / "variant.json")


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def input_changes(recorded: Any, now: dict[str, Any]) -> list[str]:
    """How a run's ``recorded`` inputs (``variant.json``'s ``inputs``) differ from the inputs
    ``now`` (:func:`wam_mic.sweeps.executor.variant_inputs`): one phrase each, none when they
    are the same."""
    if not isinstance(recorded, dict):
        return ["its variant.json records no inputs (it was run by an earlier wam_mic)"]
    changes = []
    if recorded.get("wam_mic") != now["wam_mic"]:
        changes.append(f"it was run by wam_mic {recorded.get('wam_mic')}, this is {now['wam_mic']}")
    if recorded.get("seed") != now["seed"]:
        changes.append(f"its seed was {recorded.get('seed')}, it is {now['seed']}")
    if recorded.get("scenario_sha256") != now["scenario_sha256"]:
        changes.append("its scenario.toml changed")
    if recorded.get("policy_file") != now.get("policy_file"):
        changes.append("its plug-in policy's file changed")
    if recorded.get("policy_module") != now.get("policy_module"):
        changes.append("its plug-in policy's module changed")
    before, after = recorded.get("demonstrations"), now["demonstrations"]
    if (
        not isinstance(before, list)
        or not all(isinstance(entry, dict) for entry in before)
        or [entry.get("file") for entry in before] != [entry["file"] for entry in after]
    ):
        changes.append("its list of demonstration files changed")
        return changes
    for old, new in zip(before, after, strict=True):
        if old.get("sha256") != new["sha256"]:
            changes.append(
                f"demonstration {new['file']} changed "
                f"(sha256 {str(old.get('sha256'))[:12]} -> {new['sha256'][:12]})"
            )
    return changes
