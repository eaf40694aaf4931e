"""The paper's Figs. 3-7 from a run, as matplotlib figures and PNG files.

Which figures a run gets is decided from the run itself (:func:`figures_for`):

======  ==============================  ===============================================
name    shows                           when
======  ==============================  ===============================================
fig3    demonstrated and reproduced     the hand plays a demonstration back (the
        positions (3-D) and velocities  summary has ``tracking``): there is a
        per axis                        reference to compare with
fig4    energy, stiffness, damping per  always: every run has its gains; the human's
        axis over time (3 x 3), the     force (N) on the handle, beside the
        human's force beside the        stiffness, when the human held the bag (a
        stiffness                       nonzero force)
fig5    position and velocity tracking  the run was perturbed (a nonzero ``f_ext``)
        errors, perturbations shaded
fig6    GMM ellipses (2 standard        the policy is the GMM/GMR baseline (it holds
        deviations) over the            the GMM)
        demonstrations' EE positions
fig7    x2 stiffness and damping at     the summary has uncertainty probe points;
        p1, p2, ... (GP beside GMM)     GMM bars when ``compare_baseline`` added them
======  ==============================  ===============================================

Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas, never through
``pyplot``: no global state, no display, no backend switch for the caller.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from wam_mic.errors import InputError
from wam_mic.review.entities import AXIS_COLORS, human_holds
from wam_mic.sim.log import TickLog
from wam_mic.storage import RUN_FIGURES, atomic_path

if TYPE_CHECKING:
    from wam_mic.experiments.runner import RunResult
    from wam_mic.learning.gmm import GaussianMixture

DPI = 150
"""Resolution of the written PNGs [dots per inch]."""

_AXIS = [tuple(c / 255 for c in rgb) for rgb in AXIS_COLORS]
_HAND = "#8c3cc8"  # purple, Fig. 3(a)
_DEMO = "black"  # Fig. 3
_REPRO = "#2ca02c"  # green, Fig. 3
_GP = "#d62728"  # red columns, Fig. 7
_GMM = "#2ca02c"  # green columns and ellipses, Figs. 6-7
_LABELS = ("$x_1$", "$x_2$", "$x_3$")


def _figure(width: float, height: float) -> Figure:
    figure = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


MAX_POINTS = 20_000
"""Most samples a figure draws per line: a longer run is drawn every k-th tick (a 10-minute run
at 1 kHz every 30th, 30 ms apart), which a figure cannot tell apart and which keeps its memory
bounded, whatever the run's length."""


def _thinned(log: TickLog) -> TickLog:
    """``log`` itself, or every k-th tick of it (views, no copy) when it is longer than
    :data:`MAX_POINTS`."""
    step = -(-len(log) // MAX_POINTS)
    return log if step == 1 else log[::step]


def _time(log) -> np.ndarray:
    return log.time - log.time[0]


def figure_3(result: RunResult) -> Figure:
    """Fig. 3: (a) the hand (purple), the demonstrated EE (black) and the reproduced EE
    (green) in 3-D, starts 'x' and ends 'o'; (b) EE velocities per axis, demonstrated (solid)
    against reproduced (dotted)."""
    log, demo = _thinned(result.log), result.reference
    figure = _figure(12.0, 6.0)
    grid = figure.add_gridspec(3, 2, width_ratios=[1.15, 1.0])
    ax3d = figure.add_subplot(grid[:, 0], projection="3d")
    for path, color, label in (
        (demo.hand, _HAND, "human hand (demonstrated)"),
        (demo.x, _DEMO, "EE (demonstrated)"),
        (log.x, _REPRO, "EE (reproduced)"),
    ):
        ax3d.plot(*path.T, color=color, label=label, linewidth=1.6)
        ax3d.scatter(*path[0], marker="x", color=color, s=60, depthshade=False)
        ax3d.scatter(
            *path[-1], marker="o", facecolors="none", edgecolors=color, s=60, depthshade=False
        )
    everything = np.vstack([demo.hand, demo.x, log.x])
    ax3d.set_box_aspect(np.maximum(np.ptp(everything, axis=0), 0.05))
    for set_label, name in zip(
        (ax3d.set_xlabel, ax3d.set_ylabel, ax3d.set_zlabel), _LABELS, strict=True
    ):
        set_label(f"{name} [m]")
    ax3d.set_title("(a) positions, task frame ('x' start, 'o' end)")
    ax3d.legend(loc="upper left", fontsize="small")
    ax3d.view_init(elev=22.0, azim=-60.0)

    t_demo = demo.time - demo.time[0]
    for i in range(3):
        ax = figure.add_subplot(grid[i, 1])
        ax.plot(t_demo, demo.xd[:, i], color=_DEMO, linewidth=1.4, label="demonstrated")
        ax.plot(_time(log), log.xd[:, i], ":", color=_REPRO, linewidth=2.0, label="reproduced")
        ax.set_ylabel(f"$\\dot{{x}}_{i + 1}$ [m/s]")
        ax.grid(alpha=0.3)
        if i == 0:
            ax.set_title("(b) EE linear velocities")
            ax.legend(loc="upper right", fontsize="small")
        if i == 2:
            ax.set_xlabel("t [s]")
    return figure


def figure_4(result: RunResult) -> Figure:
    """Fig. 4: energy, stiffness and damping, one row per axis; when the human held the bag,
    the force the human applied to its handle [N] beside the stiffness (beyond the paper:
    what the person feels of the robot's impedance)."""
    log = _thinned(result.log)
    t = _time(log)
    columns = [
        ("energy $E$ [m²/s²]", log.command.energy, "Energy"),
        ("stiffness $K^P$ [N/m]", np.diagonal(log.command.K_P, axis1=1, axis2=2), "Stiffness"),
        ("damping $K^V$ [N s/m]", np.diagonal(log.command.K_V, axis1=1, axis2=2), "Damping"),
    ]
    if human_holds(log):
        assert log.human_force is not None
        columns.insert(2, ("human's force $F_h$ [N]", log.human_force, "Human's force"))
    figure = _figure(4.0 * len(columns), 7.0)
    axes = figure.subplots(3, len(columns), sharex=True, squeeze=False)
    for col, (unit, values, title) in enumerate(columns):
        for row in range(3):
            ax = axes[row, col]
            ax.plot(t, values[:, row], color=_AXIS[row], linewidth=1.5)
            ax.set_ylabel(f"{_LABELS[row]}: {unit}")
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(title)
            if row == 2:
                ax.set_xlabel("t [s]")
    return figure


def _pulses(log) -> list[tuple[float, float]]:
    """(start, end) [s] of each stretch of nonzero external force, run time."""
    active = np.any(log.f_ext != 0.0, axis=1)
    edges = np.diff(np.r_[0, active.astype(np.int8), 0])
    t = _time(log)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(float(t[a]), float(t[b - 1]) + dt) for a, b in zip(starts, ends, strict=True)]


def figure_5(result: RunResult) -> Figure:
    """Fig. 5: position (left) and velocity (right) tracking errors ``x - x_des``,
    ``xd - xd_des`` per axis, with the perturbations shaded; a dashed line marks each pulse's
    recovery (back within 1 cm of that pulse's counterfactual for good; ``summary.json``'s
    ``recovery_s``), and the errors of the run without any pulse are drawn thin beside."""
    log = _thinned(result.log)
    recoveries = [
        p["start_s"] + p["duration_s"] + p["recovery_s"] - log.time[0]
        for p in result.summary["perturbations"]
        if p.get("recovery_s") is not None
    ]
    unperturbed = None if result.unperturbed is None else _thinned(result.unperturbed)
    t = _time(log)
    errors = (
        ("position error [m]", log.x - log.command.x_des, "Position error $x - \\hat{x}$"),
        (
            "velocity error [m/s]",
            log.xd - log.command.xd_des,
            "Velocity error $\\dot{x} - \\dot{\\hat{x}}$",
        ),
    )
    figure = _figure(11.0, 7.0)
    axes = figure.subplots(3, 2, sharex=True, squeeze=False)
    pulses = _pulses(log)
    for col, (unit, values, title) in enumerate(errors):
        for row in range(3):
            ax = axes[row, col]
            for k, (start, end) in enumerate(pulses):
                ax.axvspan(
                    start,
                    end,
                    color="0.6",
                    alpha=0.35,
                    linewidth=0,
                    label="perturbation" if k == 0 else None,
                )
            ax.plot(t, values[:, row], color=_AXIS[row], linewidth=1.4)
            if unperturbed is not None:
                reference = (
                    unperturbed.x - unperturbed.command.x_des
                    if col == 0
                    else unperturbed.xd - unperturbed.command.xd_des
                )
                ax.plot(
                    t,
                    reference[:, row],
                    color="0.35",
                    linewidth=0.7,
                    label="unperturbed" if row == 0 else None,
                )
            for k, recovered in enumerate(recoveries):
                ax.axvline(
                    recovered,
                    color="k",
                    linestyle="--",
                    linewidth=0.9,
                    label="recovered (1 cm)" if k == 0 and row == 0 else None,
                )
            ax.axhline(0.0, color="0.3", linewidth=0.6)
            ax.set_ylabel(f"{_LABELS[row]}: {unit}")
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(title)
                ax.legend(loc="upper right", fontsize="small")
            if row == 2:
                ax.set_xlabel("t [s]")
    return figure


def gmm_of(result: RunResult) -> tuple[GaussianMixture | None, int | None]:
    """The run's GMM (a :class:`~wam_mic.learning.gmm.GaussianMixture` over
    ``[hand, x, xd]``) and the index of ``x`` in it, or ``(None, None)``."""
    from wam_mic.policy.gmr_mic import GMRPolicy

    if not isinstance(result.policy, GMRPolicy):
        return None, None
    return result.policy.gmm, len(result.policy.input_indices)


def covariance_ellipse(mean, covariance, n_std: float = 2.0, **style) -> Ellipse:
    """The ``n_std`` standard-deviation contour of a 2-D Gaussian, as a patch.

    Args:
        mean: shape (2,).
        covariance: shape (2, 2), symmetric positive definite.
        n_std: how many standard deviations the semi-axes span.
    """
    variances, axes = np.linalg.eigh(covariance)
    angle = np.degrees(np.arctan2(axes[1, 1], axes[0, 1]))
    width, height = 2.0 * n_std * np.sqrt(np.clip(variances[::-1], 0.0, None))
    return Ellipse(xy=mean, width=width, height=height, angle=angle, **style)


def figure_6(result: RunResult) -> Figure:
    """Fig. 6: the demonstrations' EE positions (grey) and the GMM's components, projected
    on the planes x1-x2, x1-x3, x2-x3 (green ellipses, two standard deviations).

    Raises:
        InputError: the run's policy holds no GMM.
    """
    gmm, start = gmm_of(result)
    if gmm is None or start is None:
        raise InputError("figure_6: the run's policy has no GMM (not the GMM/GMR baseline)")
    x = slice(start, start + 3)
    points = np.vstack([d.x for d in result.demonstrations])
    figure = _figure(13.0, 4.6)
    axes = figure.subplots(1, 3, squeeze=False)[0]
    for ax, (i, j) in zip(axes, ((0, 1), (0, 2), (1, 2)), strict=True):
        ax.scatter(points[:, i], points[:, j], s=2, color="0.6", label="demonstrated EE")
        for k in range(gmm.n_components):
            mean = gmm.means[k, x][[i, j]]
            covariance = gmm.covariances[k, x, x][np.ix_([i, j], [i, j])]
            ax.add_patch(
                covariance_ellipse(
                    mean,
                    covariance,
                    facecolor=(*_rgb(_GMM), 0.25),
                    edgecolor=_GMM,
                    linewidth=1.5,
                    label="GMM component (2 s.d.)" if k == 0 else None,
                )
            )
            ax.plot(*mean, "+", color="darkgreen", markersize=8)
        ax.set_xlabel(f"{_LABELS[i]} [m]")
        ax.set_ylabel(f"{_LABELS[j]} [m]")
        ax.set_title(f"{_LABELS[i]}-{_LABELS[j]}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    figure.suptitle(
        f"{len(result.demonstrations)} demonstrations, GMM of {gmm.n_components} components"
    )
    return figure


def _rgb(color: str) -> tuple[float, float, float]:
    from matplotlib.colors import to_rgb

    return to_rgb(color)


_PROBED = {"gp": ("GP", _GP), "gmm": ("GMM", _GMM)}
"""The paper's two policies in Fig. 7: label and colour."""
_OTHERS = ("#1f77b4", "#ff7f0e", "#8c564b", "#7f7f7f")
"""Colours of any other probed policy (a plug-in's, the constant one), in turn."""


def _probed_policies(points: dict) -> list[tuple[str, str, str]]:
    """``(key, label, colour)`` of each policy with probe values in the summary's
    ``uncertainty.points``: the GP and the GMM baseline first, as in the paper, then any
    other (a plug-in's, the constant one) in the summary's order."""
    policies = [(name, *_PROBED[name]) for name in _PROBED if points.get(name)]
    others = [name for name, values in points.items() if values and name not in _PROBED]
    colors = iter(_OTHERS)
    return policies + [(name, name, next(colors, "black")) for name in others]


def figure_7(result: RunResult, axis: str = "x2") -> Figure:
    """Fig. 7: stiffness (left) and damping (right) along ``axis`` at the probe points, of
    every probed policy side by side: the GP policy's (red) and the GMM baseline's (green),
    as in the paper, then a plug-in's or the constant policy's when the run used one.

    The gains span decades (the GP's fall to its far-field 0.1 N/m while the GMM's stay
    high), so the value axis is logarithmic and every bar is labelled with its value.

    Raises:
        ValueError: the summary holds no probe values (:func:`figures_for` then leaves the
            figure out).
    """
    probes = result.summary["uncertainty"]["points"]
    policies = _probed_policies(probes)
    if not policies:
        raise ValueError("figure 7: the summary holds no probed gains")
    reference = probes[policies[0][0]]
    names = [f"{p['name']}\n{p['distance_m']:g} m" for p in reference]
    figure = _figure(11.0, 4.6)
    axes = figure.subplots(1, 2, squeeze=False)[0]
    width = 0.8 / len(policies)
    for ax, (key, unit, title) in zip(
        axes,
        (("stiffness", "N/m", "Stiffness"), ("damping", "N s/m", "Damping")),
        strict=True,
    ):
        for n, (name, label, color) in enumerate(policies):
            values = [p[key][axis] for p in probes[name]]
            offsets = np.arange(len(values)) + (n - 0.5 * (len(policies) - 1)) * width
            bars = ax.bar(offsets, values, width=width, color=color, label=label)
            ax.bar_label(bars, labels=[f"{v:.3g}" for v in values], fontsize="small", padding=2)
        ax.set_xticks(np.arange(len(names)), names)
        ax.set_yscale("log")
        ax.set_xlabel("probe point (distance from the demonstrated hand position)")
        ax.set_ylabel(f"{title} along ${axis[0]}_{axis[1:]}$ [{unit}]")
        ax.set_title(f"{title} ${axis[0]}_{axis[1:]}$")
        ax.grid(alpha=0.3, axis="y", which="both")
        low, high = ax.get_ylim()
        ax.set_ylim(low, high * 3.0)  # room for the value labels on a log axis
    handles, labels = axes[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside upper center", ncol=len(policies))
    return figure


FIGURES: dict[str, tuple[str, Callable[..., Figure]]] = {
    name: (RUN_FIGURES[name], build)
    for name, build in (
        ("fig3", figure_3),
        ("fig4", figure_4),
        ("fig5", figure_5),
        ("fig6", figure_6),
        ("fig7", figure_7),
    )
}
"""Name -> (file name, builder) of every figure."""


def figures_for(result: RunResult) -> list[str]:
    """The figures ``result`` concerns (the rule in the module docstring), in paper order."""
    names = []
    if result.summary.get("tracking") is not None:
        names.append("fig3")
    names.append("fig4")
    if np.any(result.log.f_ext != 0.0):
        names.append("fig5")
    if gmm_of(result)[0] is not None:
        names.append("fig6")
    if any(result.summary.get("uncertainty", {}).get("points", {}).values()):
        names.append("fig7")
    return names


def make_figure(result: RunResult, name: str) -> Figure:
    """Build figure ``name`` (``"fig3"`` ... ``"fig7"``) of ``result``.

    Raises:
        KeyError: no such figure.
    """
    return FIGURES[name][1](result)


def write_figures(
    result: RunResult, folder: str | os.PathLike, say: Callable[[str], None] | None = None
) -> list[Path]:
    """Write the PNG of every figure the run concerns into ``folder`` (created); return them.

    Each file is written whole or not at all (:func:`wam_mic.storage.atomic_path`). Of a run
    that is not ``ok`` (a degraded run's states may be astronomically large, which
    Matplotlib cannot lay out), a figure that cannot be drawn is left out and said through
    ``say``; of an ``ok`` run, any failure is raised.

    Raises:
        StorageError: a write failed (disk full, a file-size limit, permission); the
            message names the figure's file, which is left as it was.
    """
    folder = Path(folder)
    degraded = result.summary.get("status", "ok") != "ok"
    written = []
    for name in figures_for(result):
        file_name, build = FIGURES[name]
        path = folder / file_name
        try:
            with warnings.catch_warnings():
                if degraded:  # its overflowed numbers warn as they are laid out: said once
                    warnings.simplefilter("ignore", RuntimeWarning)
                figure = build(result)
                with atomic_path(path) as tmp:
                    figure.savefig(tmp, dpi=DPI)
        except (ValueError, ArithmeticError) as exc:  # LinAlgError is a ValueError
            if not degraded:
                raise
            if say is not None:
                reason = " ".join(f"{type(exc).__name__}: {exc}".split())
                say(f"{file_name} not drawn: the run is degraded ({reason})")
            continue
        written.append(path)
    return written
