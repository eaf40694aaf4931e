"""A sweep's figures, read from their matplotlib artists: titles, labels with units, a
legend, failed and never-recovering variants shown, no colour bar for a constant, fonts at a
column's width, and an SVG beside each PNG. And the units they print
(wam_mic.experiments.units)."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import tomli_w
from matplotlib.patches import Rectangle
from matplotlib.text import Text

from wam_mic.experiments import run, scenario
from wam_mic.experiments.scenario import load_scenario
from wam_mic.experiments.units import shown, unit
from wam_mic.sweeps import flatten, load_sweep
from wam_mic.sweeps.figures import (
    FONT_PT,
    WIDTH_IN,
    heatmap_figure,
    line_figure,
    plot_axes,
    write_figures,
)

PUSH = """
base = "base.toml"
[[axis]]
name = "push"
key = ["perturbations.0.force"]
values = [10.0, 50.0, 100.0]
along = [[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
[[axis]]
key = "policy.kind"
values = ["gp", "gmm"]
"""

GRID = """
base = "base.toml"
metrics = ["tracking.rms_position_m.x2", "torques.saturated_fraction"]
[[axis]]
key = "policy.lambda_R"
logspace = [0.01, 1.0, 3]
[[axis]]
key = "policy.length_scale"
values = [0.05, 0.1]
"""


def _sweep(folder: Path, text: str):
    repo = Path(__file__).resolve().parents[1]
    table = {
        "plant": {"kind": "pointmass"},
        "duration": 1.0,
        "demonstrations": {"files": ["bundled:data/transport_demo_0.npz"]},
        "perturbations": [{"start": 0.2, "duration": 0.05}],
    }
    assert (repo / "scenarios" / "data" / "transport_demo_0.npz").is_file()
    (folder / "base.toml").write_text(tomli_w.dumps(table))
    (folder / "sweep.toml").write_text(text)
    return load_sweep(folder / "sweep.toml")


def _push_rows():
    """GP and GMM, pushes of 10-100 N along -x1 and -x3: the GP's 100 N push along -x1
    failed (no result), its 50 N one along -x3 never recovered (no recovery_s), the GMM's
    10 N along -x1 is degraded."""
    rows = []
    for kind in ("gp", "gmm"):
        for direction in ("[-1.0, 0.0, 0.0]", "[0.0, 0.0, -1.0]"):
            for magnitude in (10.0, 50.0, 100.0):
                row = {"status": "ok", "policy.kind": kind, "push.magnitude": magnitude,
                       "push.direction": direction,
                       "perturbations.0.recovery_s": magnitude / 100.0,
                       "perturbations.0.max_deviation_m.x1": magnitude * 1e-3,
                       "perturbations.0.max_deviation_m.x2": magnitude * 2e-3}  # fmt: skip
                rows.append(row)
    gp_x1 = [r for r in rows if r["policy.kind"] == "gp" and r["push.direction"][1] == "-"]
    failed = next(r for r in gp_x1 if r["push.magnitude"] == 100.0)
    for key in [k for k in failed if k.startswith("perturbations")]:
        del failed[key]
    failed.update(status="error", error="RuntimeError: boom")
    never = next(
        r for r in rows
        if r["policy.kind"] == "gp" and r["push.direction"].startswith("[0.0")
        and r["push.magnitude"] == 50.0
    )  # fmt: skip
    del never["perturbations.0.recovery_s"]
    degraded = next(r for r in rows if r["policy.kind"] == "gmm" and r["push.magnitude"] == 10.0)
    degraded["status"] = "degraded"
    return rows


def _texts(figure):
    return [t for t in figure.findobj(Text) if t.get_text() and t.get_visible()]


def _legend_labels(figure):
    return [t.get_text() for legend in figure.legends for t in legend.get_texts()]


def _markers(figure, marker):
    """The panels' lines drawn with ``marker`` (not the legend's)."""
    return [line for ax in figure.axes for line in ax.lines if line.get_marker() == marker]


@pytest.mark.parametrize("kind", ["gmm", "variance_threshold"])
def test_the_legend_stays_inside_the_figure(tmp_path, kind):
    """Six entries of ``-x1, variance_threshold``: two columns ran off both edges of the
    3.5 in figure (the first column's markers and the last characters cut); such labels
    take one column."""
    sweep = _sweep(tmp_path, PUSH)
    rows = [{**r, "policy.kind": kind if r["policy.kind"] == "gmm" else "gp"} for r in _push_rows()]
    numeric, categorical = plot_axes(sweep, rows)
    figure = line_figure(rows, ["perturbations.0.recovery_s"], numeric[0], categorical)
    figure.canvas.draw()
    (legend,) = figure.legends
    box, page = legend.get_window_extent(), figure.bbox
    assert page.x0 <= box.x0 and box.x1 <= page.x1 and page.y0 <= box.y0, (box, page)
    columns = {round(t.get_window_extent().x0) for t in legend.get_texts()}
    assert len(columns) == (2 if kind == "gmm" else 1)  # short labels keep two columns


def test_a_line_figure_has_a_title_units_and_a_legend_and_shows_every_variant(tmp_path):
    sweep = _sweep(tmp_path, PUSH)
    rows = _push_rows()
    numeric, categorical = plot_axes(sweep, rows)
    assert [a.column for a in numeric] == ["push.magnitude"]
    recovery = line_figure(rows, ["perturbations.0.recovery_s"], numeric[0], categorical)
    deviation = line_figure(
        rows,
        ["perturbations.0.max_deviation_m.x1", "perturbations.0.max_deviation_m.x2"],
        numeric[0],
        categorical,
    )
    for figure in (recovery, deviation):
        title = figure.get_suptitle()
        assert title and "." not in title and "_" not in title  # words, not a column
        assert figure.get_size_inches()[0] == pytest.approx(WIDTH_IN)
        assert min(t.get_fontsize() for t in _texts(figure)) >= FONT_PT
        panels = [a for a in figure.axes if a.get_visible()]
        assert panels[-1].get_xlabel() == "push magnitude [N]"  # the force's unit
        labels = _legend_labels(figure)
        assert {"-x1, gp", "-x3, gp", "-x1, gmm", "-x3, gmm"} <= set(labels)
        assert "run failed" in labels and "degraded run" in labels
    assert [a.get_ylabel() for a in deviation.axes] == ["x1 [mm]", "x2 [mm]"]  # m as mm
    assert recovery.axes[0].get_ylabel() == "recovery [s]"
    assert "never recovered" in _legend_labels(recovery)
    # the failed variant: a cross at 100 N on every panel; the one that never recovered: a
    # triangle at 50 N on the recovery panel
    for figure, panels in ((recovery, 1), (deviation, 2)):
        crosses = [line for line in _markers(figure, "x") if list(line.get_xdata()) == [100.0]]
        assert len(crosses) == panels
    (triangle,) = _markers(recovery, "^")
    assert list(triangle.get_xdata()) == [50.0]
    assert not _markers(deviation, "^")  # every run that ran gave its deviation
    # and 100 N is in view on every panel, though the only run there of the GP failed
    assert recovery.axes[0].get_xlim()[1] > 100.0


def test_a_heatmap_of_a_constant_has_no_colour_bar_and_says_so(tmp_path):
    sweep = _sweep(tmp_path, GRID)
    rows = []
    for lam in (0.01, 0.1, 1.0):
        for scale in (0.05, 0.1):
            rows.append({"status": "ok", "policy.lambda_R": lam, "policy.length_scale": scale,
                         "tracking.rms_position_m.x2": lam * scale,
                         "torques.saturated_fraction": 0.0})  # fmt: skip
    rows[-1] = {"status": "error", "policy.lambda_R": 1.0, "policy.length_scale": 0.1}
    numeric, categorical = plot_axes(sweep, rows)
    xy = (numeric[0], numeric[1])
    constant = heatmap_figure(rows, "torques.saturated_fraction", xy, categorical)
    assert len(constant.axes) == 1  # the panel alone: no colour bar's axes
    assert "constant: 0" in constant.get_suptitle()
    varying = heatmap_figure(rows, "tracking.rms_position_m.x2", xy, categorical)
    panel, bar = varying.axes
    assert bar.get_ylabel() == "tracking rms position x2 [mm]"
    assert panel.get_xlabel() == "policy lambda R [s^2]"
    assert panel.get_ylabel() == "policy length scale [mm]"
    for figure in (constant, varying):  # the failed cell hatched, with its legend entry
        hatched = [p for p in figure.axes[0].patches if isinstance(p, Rectangle) and p.get_hatch()]
        assert [(p.get_x(), p.get_y()) for p in hatched] == [(1.5, 0.5)]  # lambda_R 1, 0.1 m
        assert _legend_labels(figure) == ["run failed"]
        assert min(t.get_fontsize() for t in _texts(figure)) >= FONT_PT
        assert figure.get_size_inches()[0] == pytest.approx(WIDTH_IN)


def test_each_figure_is_written_as_png_and_valid_svg_side_by_side(tmp_path):
    sweep = _sweep(tmp_path, PUSH)
    written = write_figures(sweep, _push_rows(), tmp_path / "figures")
    stems = {p.stem for p in written}
    assert stems == {"perturbations.0.recovery_s", "perturbations.0.max_deviation_m"}
    assert sorted(p.name for p in (tmp_path / "figures").iterdir()) == sorted(
        p.name for p in written
    )  # nothing else: no temporary file left
    for stem in stems:
        png = tmp_path / "figures" / f"{stem}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        root = ET.parse(tmp_path / "figures" / f"{stem}.svg").getroot()
        assert root.tag == "{http://www.w3.org/2000/svg}svg"
        assert float(root.get("width").removesuffix("pt")) == pytest.approx(WIDTH_IN * 72)


# --- units ---------------------------------------------------------------------------------


def test_units_of_summary_keys_and_scenario_parameters():
    assert unit("tracking.rms_position_m.x2") == "m"
    assert unit("perturbations.1.recovery_s") == "s"
    assert unit("limits.min_joint_margin_rad.6") == "rad"
    assert unit("torques.max_abs_Nm.0") == "N m"
    assert unit("passivity.injected_energy_J_per_kg") == "J/kg"
    assert unit("uncertainty.points.gp.p1.stiffness.x2") == "N/m"
    assert unit("gains.max_damping.x1") == "N s/m"
    assert unit("torques.saturated_fraction") == ""
    assert unit("perturbations.0.force") == unit("perturbations.1.force.2") == "N"
    assert unit("push.magnitude") is None  # an axis's own name: its key has the unit
    assert shown("tracking.rms_position_m.x2").factor == 1e3
    assert shown("tracking.rms_position_m.x2").label("rms") == "rms [mm]"


def _documented_units():
    """Each field of the scenario's config dataclasses with the unit its docstring states
    (its last "[...]"), by dotted path as a sweep axis names it; a field a table inherits
    from a library class (PolicyConfig's from UncertaintyAwareParameters) by that class's."""
    sections = {"PlantConfig": "plant", "HumanConfig": "human", "PolicyConfig": "policy",
                "PerturbationConfig": "perturbations.0", "SensorConfig": "sensor",
                "HandConfig": "hand", "UncertaintyConfig": "uncertainty",
                "Scenario": ""}  # fmt: skip
    classes = [
        (klass, prefix)
        for name, prefix in sections.items()
        for klass in reversed(getattr(scenario, name).__mro__)  # a base first: overridden after
        if dataclasses.is_dataclass(klass)
    ]
    found = {}
    for klass, prefix in classes:
        node = ast.parse(inspect.getsource(klass)).body[0]
        body = node.body
        for field, doc in itertools.pairwise(body):
            if not (isinstance(field, ast.AnnAssign) and isinstance(doc, ast.Expr)):
                continue
            text = doc.value.value if isinstance(doc.value, ast.Constant) else ""
            brackets = [part.split("]")[0] for part in str(text).split("[")[1:]]
            units = [b for b in brackets if b and not b.startswith(":") and "`" not in b]
            if units:
                found[f"{prefix}.{field.target.id}" if prefix else field.target.id] = units[0]
    return found


def test_the_units_of_scenario_parameters_are_those_their_docstrings_state():
    documented = _documented_units()
    assert {"policy.lambda_R", "policy.length_scale", "perturbations.0.force"} <= set(documented)
    for path, stated in documented.items():
        assert unit(path) == stated, path


def test_every_number_of_a_summary_has_a_unit():
    base = load_scenario("transport")
    pulse = scenario.PerturbationConfig(start=0.2, duration=0.05)
    result = run(dataclasses.replace(base, duration=0.4, perturbations=(pulse,)))
    numbers = {
        k: v
        for k, v in flatten(result.summary).items()
        if isinstance(v, int | float) and not isinstance(v, bool)
    }
    assert "perturbations.0.recovery_s" in numbers or "perturbations.0.start_s" in numbers
    assert [k for k in numbers if unit(k) is None] == []
