"""A sweep's figures: its key metrics against its numeric axes, sized for a paper's column.

- One numeric axis (a number axis, or an ``along`` axis's magnitude): one figure per metric
  group (``perturbations.0.max_deviation_m``: panels x1, x2, x3, stacked), each metric
  against the axis, one line per combination of the categorical axes' values (GP beside
  GMM; an ``along`` axis's directions). Repeats are averaged.
- Two numeric axes: one heatmap per metric, one panel per combination of the categorical
  axes' values, stacked.
- Otherwise: none.

What each figure shows:

- a title in words and every axis labelled with its unit, from
  :mod:`wam_mic.experiments.units` (metres shown as millimetres; an axis's unit is that of
  the scenario key it sets: ``push.magnitude`` [N]); a legend;
- a variant that failed (status other than ``ok`` or ``degraded``: no result) as a cross on
  the panel's lower edge, one whose run gave no value for the metric (a pulse it never
  recovered from: ``recovery_s`` is ``null``) as a triangle on its upper edge, a degraded
  run's value as a hollow marker: none is dropped, each has its legend entry; in a heatmap,
  hatched cells, also with a legend entry;
- a metric that takes one value everywhere: no colour bar (it would span a meaningless
  interval), "constant: VALUE" in the title instead.

Figures are :data:`WIDTH_IN` wide, every font at least :data:`FONT_PT` at that size, and
are written as PNG (:data:`DPI`) and SVG side by side. They are built on
:class:`matplotlib.figure.Figure` with the Agg canvas, never through ``pyplot``.

The metrics are the table's columns that the sweep's ``metrics`` patterns select
(:data:`wam_mic.sweeps.spec.KEY_METRICS` by default).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.transforms import ScaledTranslation

from wam_mic.experiments.units import Shown, quantity, shown
from wam_mic.storage import atomic_path
from wam_mic.sweeps.spec import Sweep

DPI = 300
"""Resolution of the written PNGs [dots per inch]."""

WIDTH_IN = 3.5
"""Width of every figure [in]: one column of a two-column paper."""

FONT_PT = 8.0
"""The smallest font of a figure [pt], at :data:`WIDTH_IN`."""

FORMATS = ("png", "svg")
"""The files written for each figure, side by side."""

OK_STATUSES = ("ok", "degraded")
"""Statuses of a run that gave a result (a degraded one is drawn, hollow)."""

_COMPONENTS = ("x1", "x2", "x3", "norm")
_STYLES = ("-", "--", ":", "-.")
_MARKERS = ("o", "s", "D", "v")
_FAILED = "x"
_NO_VALUE = "^"
_HATCH = "////"

_RC: dict[Any, Any] = {
    "font.size": FONT_PT,
    "axes.titlesize": FONT_PT,
    "axes.labelsize": FONT_PT,
    "xtick.labelsize": FONT_PT,
    "ytick.labelsize": FONT_PT,
    "legend.fontsize": FONT_PT,
    "legend.title_fontsize": FONT_PT,
    "figure.titlesize": FONT_PT + 1,
    "svg.hashsalt": "wam_mic",  # the same figure, the same SVG ids
}


@dataclass(frozen=True)
class PlotAxis:
    """A table column that varies across the sweep, as a figure uses it."""

    column: str
    log: bool = False
    """Drawn on a log scale (a ``logspace`` axis)."""
    key: str | None = None
    """The scenario key the column's values set, whose unit it has (``push.magnitude``:
    ``perturbations.0.force``); ``None``: the column itself."""

    @property
    def shown(self) -> Shown:
        """Its unit as the figure shows it."""
        return shown(self.key or self.column)

    @property
    def label(self) -> str:
        """Its name as words, with its unit."""
        return self.shown.label(self.column.replace(".", " ").replace("_", " "))


def plot_axes(sweep: Sweep, rows: list[dict[str, Any]]) -> tuple[list[PlotAxis], list[PlotAxis]]:
    """The numeric and the categorical axes that take more than one value in ``rows``."""
    numeric, categorical = [], []
    for axis in sweep.axes:
        if axis.magnitudes is not None:
            numeric.append(PlotAxis(f"{axis.name}.magnitude", axis.spacing == "log", axis.keys[0]))
            categorical.append(PlotAxis(f"{axis.name}.direction"))
        elif axis.numeric:
            numeric.append(PlotAxis(axis.name, axis.spacing == "log", axis.keys[0]))
        else:
            categorical.append(PlotAxis(axis.name))

    def varies(axis: PlotAxis) -> bool:
        return len({_key(row.get(axis.column)) for row in rows}) > 1

    return [a for a in numeric if varies(a)], [a for a in categorical if varies(a)]


def _key(value: Any) -> Any:
    return repr(value) if isinstance(value, list | dict) else value


def _groups(columns: list[str]) -> dict[str, list[str]]:
    """Metric columns grouped by their path without a trailing axis (x1, x2, x3, norm) or
    list index (a joint)."""
    groups: dict[str, list[str]] = {}
    for column in columns:
        head, _, tail = column.rpartition(".")
        member = head and (tail in _COMPONENTS or tail.isdigit())
        groups.setdefault(head if member else column, []).append(column)
    return groups


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _numbers(rows: list[dict[str, Any]], column: str) -> bool:
    return any(_number(row.get(column)) for row in rows)


def _failed(row: dict[str, Any]) -> bool:
    return row.get("status") not in OK_STATUSES


@dataclass(frozen=True)
class _Point:
    """A metric at one value of the numeric axis (or cell), over the rows there."""

    value: float
    """The mean of the rows' finite values, shown units; NaN when none has one."""
    failed: int
    """Rows whose run failed (no result)."""
    missing: int
    """Rows whose run gave no value for the metric."""
    degraded: bool
    """Some row with a value is of a degraded run."""


def _point(rows: list[dict[str, Any]], column: str, factor: float) -> _Point:
    values = [r[column] for r in rows if not _failed(r) and _number(r.get(column))]
    failed = sum(1 for r in rows if _failed(r))
    missing = sum(1 for r in rows if not _failed(r) and not _number(r.get(column)))
    degraded = any(r.get("status") == "degraded" and _number(r.get(column)) for r in rows)
    value = factor * float(np.mean(values)) if values else float("nan")
    return _Point(value, failed, missing, degraded)


def _combinations(rows, categorical: list[PlotAxis]) -> list[tuple]:
    seen: dict[tuple, None] = {}
    for row in rows:
        seen.setdefault(tuple(row.get(a.column) for a in categorical))
    return list(seen)


def _value_text(value: Any) -> str:
    """A categorical value in words: a unit vector along a task axis as ``-x1``."""
    if isinstance(value, str) and value.startswith("["):
        try:
            value = json.loads(value)
        except ValueError:
            return value
    if isinstance(value, list) and len(value) == 3 and all(_number(v) for v in value):
        nonzero = [(i, v) for i, v in enumerate(value) if v != 0]
        if len(nonzero) == 1:
            i, v = nonzero[0]
            return f"{'-' if v < 0 else '+'}x{i + 1}"
    return str(value)


def _label(combination: tuple) -> str:
    return ", ".join(_value_text(v) for v in combination) or "all variants"


def _legend_title(categorical: list[PlotAxis]) -> str | None:
    return ", ".join(a.column.replace(".", " ") for a in categorical) or None


def _figure(height: float) -> Figure:
    figure = Figure(figsize=(WIDTH_IN, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _missing_word(column: str) -> str:
    return "never recovered" if "recovery" in column else "no value"


def line_figure(
    rows, metric_columns: list[str], x: PlotAxis, categorical: list[PlotAxis]
) -> Figure:
    """Each of ``metric_columns`` against ``x`` (a panel each, stacked), a line per
    combination of the categorical axes; failed runs and missing values marked (see the
    module)."""
    with matplotlib.rc_context(_RC):
        return _line_figure(rows, metric_columns, x, categorical)


LEGEND_COLUMN_CHARS = 20
"""Longest legend label [characters] that two columns fit in :data:`WIDTH_IN` at
:data:`FONT_PT`; a longer one puts the legend in one column, which the figure grows for."""


def _legend_columns(labels: list[str]) -> int:
    return 2 if max(map(len, labels), default=0) <= LEGEND_COLUMN_CHARS else 1


def _line_figure(rows, metric_columns, x, categorical) -> Figure:
    combinations = _combinations(rows, categorical)
    columns = _legend_columns([_label(c) for c in combinations])
    legend_rows = -(-(len(combinations) + 2) // columns)
    figure = _figure(1.45 * len(metric_columns) + 0.25 * legend_rows + 0.5)
    panels = figure.subplots(len(metric_columns), 1, squeeze=False, sharex=True)[:, 0]
    first = [c[0] for c in combinations] if categorical else [None]
    colours = {value: f"C{i % 10}" for i, value in enumerate(dict.fromkeys(map(_key, first)))}
    others = dict.fromkeys(c[1:] for c in combinations)  # the other axes' values: a style
    styles = {key: i for i, key in enumerate(others)}
    group = _group_name(metric_columns)
    unit = shown(metric_columns[0])
    flags = {"failed": False, "missing": False, "degraded": False}
    for panel, column in zip(panels, metric_columns, strict=True):
        for index, combination in enumerate(combinations):
            chosen = [r for r in rows if tuple(r.get(a.column) for a in categorical) == combination]
            xs = sorted({r[x.column] for r in chosen if _number(r.get(x.column))})
            points = [
                _point([r for r in chosen if r.get(x.column) == v], column, unit.factor) for v in xs
            ]
            xs_shown = [x.shown.factor * v for v in xs]
            colour = colours[_key(combination[0]) if categorical else None]
            style = styles[combination[1:]]
            panel.plot(
                xs_shown,
                [p.value for p in points],
                marker=_MARKERS[style % len(_MARKERS)],
                markersize=3.5,
                linewidth=1.0,
                color=colour,
                linestyle=_STYLES[style % len(_STYLES)],
                label=_label(combination),
            )
            hollow = [(u, p.value) for u, p in zip(xs_shown, points, strict=True) if p.degraded]
            if hollow:
                flags["degraded"] = True
                panel.plot(*zip(*hollow, strict=True), linestyle="none", marker="o",
                           markersize=6, markerfacecolor="none", color=colour)  # fmt: skip
            # x in data, y in the panel's [0, 1]; markers of the combinations side by side
            shift = (index - (len(combinations) - 1) / 2) * 4.0 / 72.0  # 4 pt apart [in]
            edge = panel.get_xaxis_transform() + ScaledTranslation(
                shift, 0.0, figure.dpi_scale_trans
            )
            for u, p in zip(xs_shown, points, strict=True):
                if p.failed:
                    flags["failed"] = True
                    panel.plot(u, 0.04, marker=_FAILED, markersize=6, color=colour,
                               transform=edge, clip_on=False, linestyle="none")  # fmt: skip
                if p.missing:
                    flags["missing"] = True
                    panel.plot(u, 0.96, marker=_NO_VALUE, markersize=5, color=colour,
                               transform=edge, clip_on=False, linestyle="none")  # fmt: skip
        member = column.rpartition(".")[2] if column != group else ""
        panel.set_ylabel(unit.label(member or quantity(column.rpartition(".")[2])))
        if x.log:
            panel.set_xscale("log")
        panel.grid(alpha=0.3)
    panels[-1].set_xlabel(x.label)
    # Every value of the axis in view, those where no run gave a value (drawn on the edge,
    # outside the data limits) too.
    every = [x.shown.factor * r[x.column] for r in rows if _number(r.get(x.column))]
    if every:
        panels[-1].set_xlim(*_padded(min(every), max(every), x.log))
    handles, labels = panels[0].get_legend_handles_labels()
    handles, labels = list(handles), list(labels)
    for flag, handle in (
        ("failed", Line2D([], [], marker=_FAILED, color="0.3", linestyle="none")),
        ("missing", Line2D([], [], marker=_NO_VALUE, color="0.3", linestyle="none")),
        ("degraded", Line2D([], [], marker="o", markerfacecolor="none", color="0.3",
                            linestyle="none")),
    ):  # fmt: skip
        if flags[flag]:
            handles.append(handle)
            labels.append(
                {"failed": "run failed", "degraded": "degraded run"}.get(flag, _missing_word(group))
            )
    figure.legend(
        handles,
        labels,
        loc="outside lower center",
        ncols=_legend_columns(labels),
        title=_legend_title(categorical),
        frameon=False,
    )
    figure.suptitle(quantity(group))
    return figure


def _padded(low: float, high: float, log: bool, margin: float = 0.05) -> tuple[float, float]:
    """``[low, high]`` widened by ``margin`` of its span on either side (of its log span on
    a log axis), or by one unit around a single value."""
    if log and low > 0:
        ratio = (high / low) ** margin if high > low else 2.0
        return low / ratio, high * ratio
    pad = margin * (high - low) if high > low else 1.0
    return low - pad, high + pad


def _group_name(columns: list[str]) -> str:
    groups = list(_groups(columns))
    return groups[0] if len(groups) == 1 else columns[0]


def heatmap_figure(rows, column: str, xy: tuple[PlotAxis, PlotAxis], categorical) -> Figure:
    """``column`` over two numeric axes, a panel per combination of the categorical ones
    (stacked); failed and missing cells hatched; no colour bar for a constant."""
    with matplotlib.rc_context(_RC):
        return _heatmap_figure(rows, column, xy, categorical)


def _heatmap_figure(rows, column, xy, categorical) -> Figure:
    x, y = xy
    combinations = _combinations(rows, categorical)
    figure = _figure(2.9 * len(combinations) + 0.5)
    panels = figure.subplots(len(combinations), 1, squeeze=False)[:, 0]
    xs = sorted({r[x.column] for r in rows if _number(r.get(x.column))})
    ys = sorted({r[y.column] for r in rows if _number(r.get(y.column))})
    unit = shown(column)
    grids = []
    for combination in combinations:
        chosen = [r for r in rows if tuple(r.get(a.column) for a in categorical) == combination]
        grids.append(
            [
                [_point([r for r in chosen if r.get(x.column) == u and r.get(y.column) == v],
                        column, unit.factor) for u in xs]
                for v in ys
            ]
        )  # fmt: skip
    values = np.array([[[p.value for p in line] for line in grid] for grid in grids])
    finite = values[np.isfinite(values)]
    constant = finite.size > 0 and float(finite.min()) == float(finite.max())
    low, high = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    flags = {"failed": False, "missing": False}
    image = None
    for panel, combination, grid, table in zip(panels, combinations, grids, values, strict=True):
        if constant:
            panel.imshow(np.where(np.isfinite(table), 0.15, np.nan), origin="lower",
                         aspect="auto", cmap="Greys", vmin=0, vmax=1)  # fmt: skip
        else:
            image = panel.imshow(table, origin="lower", aspect="auto", cmap="viridis",
                                 vmin=low, vmax=high)  # fmt: skip
        panel.set_xticks(range(len(xs)), [f"{x.shown.factor * u:.3g}" for u in xs])
        panel.set_yticks(range(len(ys)), [f"{y.shown.factor * v:.3g}" for v in ys])
        panel.set_xlabel(x.label)
        panel.set_ylabel(y.label)
        if categorical:
            panel.set_title(_label(combination))
        middle = 0.5 * (low + high)
        for (j, i), point in np.ndenumerate(np.array(grid, dtype=object)):
            if point.failed or point.missing:
                flags["failed" if point.failed else "missing"] = True
                panel.add_patch(Rectangle((i - 0.5, j - 0.5), 1, 1, fill=False,
                                          hatch=_HATCH, edgecolor="0.45", linewidth=0))  # fmt: skip
            if len(xs) * len(ys) <= 64 and math.isfinite(point.value):
                # dark on viridis' yellow half and on the constant's grey, light on its blue
                colour = "k" if constant or point.value > middle else "w"
                panel.text(i, j, f"{point.value:.2g}", ha="center", va="center",
                           color=colour)  # fmt: skip
    if image is not None:
        figure.colorbar(image, ax=list(panels), label=unit.label(quantity(column)))
    title = quantity(column)
    if constant:
        title += f"\nconstant: {low:.3g}" + (f" {unit.unit}" if unit.unit else "")
    figure.suptitle(title)
    handles = []
    if flags["failed"]:
        handles.append(Patch(fill=False, hatch=_HATCH, edgecolor="0.45", label="run failed"))
    if flags["missing"]:
        handles.append(
            Patch(fill=False, hatch=_HATCH, edgecolor="0.45", label=_missing_word(column))
        )
    if handles:
        figure.legend(handles=handles, loc="outside lower center", ncols=2, frameon=False)
    return figure


def write_figures(
    sweep: Sweep, rows: list[dict[str, Any]], folder: str | os.PathLike
) -> list[Path]:
    """Write the sweep's figures into ``folder`` (created if there are any), each as
    :data:`FORMATS` side by side, each file whole or not at all
    (:func:`wam_mic.storage.atomic_path`); return them (none unless one or two numeric axes
    vary).

    Raises:
        StorageError: a write failed.
    """
    numeric, categorical = plot_axes(sweep, rows)
    if len(numeric) not in (1, 2) or not rows:
        return []
    columns: dict[str, None] = {}
    for row in rows:
        columns.update(dict.fromkeys(row))
    metrics = [c for c in sweep.metric_columns(list(columns)) if _numbers(rows, c)]
    figures: list[tuple[str, Figure]] = []
    if len(numeric) == 1:
        for group, members in _groups(metrics).items():
            figures.append((group, line_figure(rows, members, numeric[0], categorical)))
    else:
        for column in metrics:
            figures.append(
                (column, heatmap_figure(rows, column, (numeric[0], numeric[1]), categorical))
            )
    folder = Path(folder)
    written = []
    for name, figure in figures:
        stem = re.sub(r"[^A-Za-z0-9._-]", "_", name)
        for suffix in FORMATS:
            path = folder / f"{stem}.{suffix}"
            with atomic_path(path) as tmp, matplotlib.rc_context(_RC):
                figure.savefig(tmp, format=suffix, dpi=DPI)
            written.append(path)
    return written
