"""The results table: one row per variant, its summary flattened to dotted columns.

Columns, in this order:

- ``variant`` (index in the sweep, from 0), ``hash`` (its run folder), ``repeat``, ``seed``,
  ``status`` (``"ok"``, ``"bad_input"``, ``"error"``, or the summary's own ``status``),
  ``error`` (the failure's message, or a degraded run's ``status_reasons``; one line, empty
  for an ok run), ``elapsed_s`` (wall time of the whole variant in its
  worker: load, fit, simulate, summarise, [s]);
- the axis values, one column per axis named by the axis: a number, string or boolean as
  it is, an array or table as a JSON string; an array of numbers also as ``NAME.0``,
  ``NAME.1``, ...; an ``along`` axis also as ``NAME.magnitude`` and ``NAME.direction``;
- every number, boolean and string of ``summary.json`` (:func:`flatten`) but the keys
  that describe the run rather than measure it (:data:`NOT_MEASURED`): dotted paths, list
  items by index, or by their ``name`` when every item has one
  (``tracking.rms_position_m.x1``, ``perturbations.0.max_deviation_m.x2``,
  ``gains.max_stiffness.x3``, ``uncertainty.points.gp.p1.stiffness.x2``,
  ``torques.max_abs_Nm.0``, ``torques.saturated_fraction``, ``real_time_factor``). A key a
  later summary adds becomes a column without a change here.

A column is boolean, integer, float or string after its values; ``null`` where a row has no
such key (a failed variant, a unit-mass run's torques).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv
import pyarrow.parquet

from wam_mic.storage import atomic_path
from wam_mic.sweeps.results import input_changes, read_facts, read_summary
from wam_mic.sweeps.spec import FIXED_COLUMNS, Sweep, Variant

NOT_MEASURED = ("scenario", "description", "seed", "status", "error", "parameters",
                "demonstrations", "versions")  # fmt: skip
"""Top-level summary keys left out of the table (``seed``, ``status`` and ``error`` have
columns of their own; ``parameters`` are the axis columns' source)."""


Scalar = bool | int | float | str


def flatten(summary: dict[str, Any], *, skip: tuple[str, ...] = NOT_MEASURED) -> dict[str, Scalar]:
    """The leaves of ``summary`` by dotted path: tables by key, lists by index, or by each
    item's ``name`` when every item is a table with a distinct one; ``None`` and empty
    containers give no column."""
    out: dict[str, Scalar] = {}

    def walk(value: Any, path: str) -> None:
        if isinstance(value, dict):
            for key, item in value.items():
                walk(item, f"{path}.{key}" if path else str(key))
        elif isinstance(value, list | tuple):
            names = [item.get("name") if isinstance(item, dict) else None for item in value]
            if names and all(isinstance(n, str) for n in names) and len(set(names)) == len(names):
                for name, item in zip(names, value, strict=True):
                    walk({k: v for k, v in item.items() if k != "name"}, f"{path}.{name}")
            else:
                for i, item in enumerate(value):
                    walk(item, f"{path}.{i}")
        elif value is not None:
            out[path] = value

    walk({k: v for k, v in summary.items() if k not in skip}, "")
    return out


def rows(
    sweep: Sweep,
    variants: tuple[Variant, ...],
    runs_dir: Path,
    *,
    inputs: Mapping[str, dict[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """One row per variant that has a summary in ``runs_dir`` (variants not yet run are
    left out), in sweep order. With ``inputs`` (each variant's inputs now, by hash: see
    :func:`wam_mic.sweeps.executor.variant_inputs`), a run whose ``variant.json`` records
    other inputs is left out too: it is the result of other files."""

    out = []
    for variant in variants:
        run_dir = runs_dir / variant.hash
        summary = read_summary(run_dir)
        if summary is None:
            continue
        facts = read_facts(run_dir) or {}
        if inputs is not None and input_changes(facts.get("inputs"), inputs[variant.hash]):
            continue
        row: dict[str, Any] = {
            "variant": variant.index,
            "hash": variant.hash,
            "repeat": variant.repeat,
            "seed": variant.seed,
            "status": str(summary.get("status", "ok")),
            "error": _error(summary),
            "elapsed_s": facts.get("elapsed_s"),
        }
        row.update(variant.columns(sweep.axes))
        for key, value in flatten(summary).items():
            row[f"summary.{key}" if key in row else key] = value  # an axis named like a metric
        out.append(row)
    return out


def _error(summary: dict[str, Any]) -> str | None:
    """What went wrong with a variant: its failure's message, or for a run that finished
    but not ``ok`` (``degraded``) its ``status_reasons`` joined; ``None`` for an ok run."""
    if summary.get("error"):
        return str(summary["error"])
    reasons = summary.get("status_reasons")
    if summary.get("status", "ok") != "ok" and isinstance(reasons, list) and reasons:
        return "; ".join(map(str, reasons))
    return None


def to_arrow(table_rows: list[dict[str, Any]]) -> pa.Table:
    """The rows as an Arrow table, columns in first-seen order, typed by their values."""
    columns: dict[str, None] = dict.fromkeys(FIXED_COLUMNS)
    for row in table_rows:
        columns.update(dict.fromkeys(row))
    arrays = {}
    for name in columns:
        values = [row.get(name) for row in table_rows]
        kind = _type(values)
        if kind == pa.string():  # a mixed column: its non-strings as JSON
            values = [v if v is None or isinstance(v, str) else json.dumps(v) for v in values]
        arrays[name] = pa.array(values, type=kind)
    return pa.table(arrays)


def _type(values: list[Any]) -> pa.DataType:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if present and all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def write_table(table_rows: list[dict[str, Any]], out_dir: str | os.PathLike) -> list[Path]:
    """Write ``results.parquet`` and ``results.csv`` into ``out_dir``, each whole or not at
    all (:func:`wam_mic.storage.atomic_path`); return their paths.

    Raises:
        StorageError: a write failed (the previous file in place).
    """
    out_dir = Path(out_dir)
    table = to_arrow(table_rows)
    written = []
    for name, write in (
        ("results.parquet", pyarrow.parquet.write_table),
        ("results.csv", pyarrow.csv.write_csv),
    ):
        path = out_dir / name
        with atomic_path(path) as tmp:
            write(table, str(tmp))
        written.append(path)
    return written


def read_table(path: str | os.PathLike) -> list[dict[str, Any]]:
    """A ``results.parquet`` as rows (dicts)."""
    return pyarrow.parquet.read_table(path).to_pylist()
