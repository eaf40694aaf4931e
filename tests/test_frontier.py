"""The frontier study (scenarios/sweeps/frontier.toml, wam_mic.sweeps.frontier): the sweep
axes it is made of (several keys at once, the base scenario, the GP's demonstration), its
table against separately run scenarios, its figure's artists and the table without it
(``--no-figures``), and the Pareto front against a brute-force check. The same numbers on Ray
are tests/test_sweeps.py's, on the Ray instance its tests share."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from wam_mic.cli import main as cli_main
from wam_mic.demos import load_demonstration
from wam_mic.errors import InputError
from wam_mic.experiments import load_scenario, run
from wam_mic.sweeps import flatten, load_sweep, resolve
from wam_mic.sweeps.executor import execute
from wam_mic.sweeps.frontier import (
    FRONT,
    frontier_figure,
    frontier_rows,
    pareto_front,
    policy_points,
    stiff_axis,
)
from wam_mic.sweeps.table import rows as table_rows

TIMING = {"elapsed_s", "wall_time_s", "real_time_factor"}

# The frontier's three experiments and two of its policies, cut short: the pushes at 0.3 s
# and 0.8 s, the hand held 0.6 s at each probe point. (An inline table is one line in TOML:
# the backslashes join them.)
REDUCED = """
study = "frontier"
[[axis]]
name = "experiment"
labels = ["transport", "perturbation", "uncertainty"]
set = [
  { base = "transport", duration = 0.5, uncertainty.compare_baseline = false },
  { base = "perturbation", duration = 1.2, uncertainty.compare_baseline = false, \
perturbations = [{ start = 0.3, duration = 0.05, force = [-50.0, -50.0, -50.0] }, \
{ start = 0.8, duration = 0.05, force = [-50.0, -50.0, -50.0] }] },
  { base = "uncertainty", uncertainty.compare_baseline = false, \
plant.human_holds_bag = true, hand.hold_duration = 0.6, hand.ramp = 0.2 },
]
[[axis]]
name = "policy"
labels = ["GP", "constant, stiff"]
set = [
  { policy.kind = "gp" },
  { policy.kind = "constant", policy.stiffness = "stiff" },
]
[[axis]]
name = "demonstration"
key = "demonstrations.first"
values = [3, 1]
"""
"""12 short WAM runs: 3 experiments x 2 policies x 2 demonstrations."""


def by_hand(name: str, first: int, policy: dict, **changes):
    """Bundled scenario ``name`` with demonstration ``first`` moved to the front and played
    back, as tests/test_scenarios.py's ``_on_demonstration`` builds it, the baseline probe
    off, ``policy`` and ``changes`` replaced: the oracle of one variant, built without the
    sweep."""
    scenario = load_scenario(name)
    files = scenario.demonstrations.files
    order = (files[first], *(f for i, f in enumerate(files) if i != first))
    scenario = dataclasses.replace(
        scenario,
        demonstrations=dataclasses.replace(scenario.demonstrations, files=order, playback=0),
        uncertainty=dataclasses.replace(scenario.uncertainty, compare_baseline=False),
        policy=dataclasses.replace(scenario.policy, **policy),
    )
    return dataclasses.replace(scenario, **changes)


def oracle(experiment: str, first: int, policy: dict):
    from wam_mic.experiments.scenario import PerturbationConfig

    if experiment == "transport":
        return by_hand("transport", first, policy, duration=0.5)
    if experiment == "perturbation":
        push = (-50.0, -50.0, -50.0)
        pulses = tuple(PerturbationConfig(start=t, duration=0.05, force=push) for t in (0.3, 0.8))
        return by_hand("perturbation", first, policy, duration=1.2, perturbations=pulses)
    scenario = by_hand("uncertainty", first, policy)
    return dataclasses.replace(
        scenario,
        plant=dataclasses.replace(scenario.plant, human_holds_bag=True),
        hand=dataclasses.replace(scenario.hand, hold_duration=0.6, ramp=0.2),
    )


POLICIES = {"GP": {"kind": "gp"}, "constant, stiff": {"kind": "constant", "stiffness": "stiff"}}


@pytest.fixture(scope="module")
def reduced(tmp_path_factory):
    """The reduced frontier, run once through ``wam-mic sweep`` on two local workers."""
    folder = tmp_path_factory.mktemp("frontier")
    path = folder / "frontier_reduced.toml"
    path.write_text(REDUCED)
    out = folder / "out"
    code = cli_main(["sweep", str(path), "--out", str(out), "--workers", "2"])
    sweep = load_sweep(path)
    variants = resolve(sweep, out / "runs")
    return sweep, variants, out, code


# --- the axes ---------------------------------------------------------------------------


def test_the_frontier_axes_resolve_to_the_scenarios_built_by_hand(tmp_path):
    """A ``set`` axis sets its keys together, ``base`` picks the scenario and
    ``demonstrations.first`` moves a demonstration to the front and plays it back: each
    variant is the scenario built by hand from the bundled ones."""
    path = tmp_path / "reduced.toml"
    path.write_text(REDUCED)
    sweep = load_sweep(path)
    variants = resolve(sweep, tmp_path / "out" / "runs")
    assert len(variants) == 12 and sweep.study == "frontier"
    for variant, (experiment, policy, first) in zip(
        variants, itertools.product(["transport", "perturbation", "uncertainty"],
                                    POLICIES, [3, 1]), strict=True
    ):  # fmt: skip
        expected = oracle(experiment, first, POLICIES[policy])
        got = variant.scenario
        assert got.name == experiment
        for field in ("plant", "human", "policy", "demonstrations", "hand", "perturbations",
                      "uncertainty", "safety", "sensor", "duration"):  # fmt: skip
            assert getattr(got, field) == getattr(expected, field), (variant.index, field)
        assert variant.columns(sweep.axes) == {
            "experiment": experiment, "policy": policy, "demonstration": first
        }  # fmt: skip


def test_the_bundled_frontier_resolves_every_policy_on_every_demonstration():
    sweep = load_sweep("frontier")
    variants = resolve(sweep, Path("/nonexistent/runs"))
    assert len(variants) == 90 and len({v.hash for v in variants}) == 90
    kinds = {
        (p.kind, p.stiffness if p.kind in ("constant", "variance_threshold") else None,
         v.scenario.safety.energy_tank)
        for v in variants for p in [v.scenario.policy]
    }  # fmt: skip
    assert kinds == {
        ("gp", None, False), ("gp", None, True), ("gmm", None, False),
        ("constant", "stiff", False), ("constant", "soft", False),
        ("variance_threshold", "stiff", False),
    }  # fmt: skip
    firsts = {v.scenario.demonstration_paths()[0].name for v in variants}
    assert firsts == {f"transport_demo_{i}.npz" for i in range(5)}
    assert all(v.scenario.demonstrations.playback == 0 for v in variants)


B = 'base = "transport"\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (B + '[[axis]]\nkey = "demonstrations.first"\nvalues = [5]\n',
         "demonstrations.first: expected an index of the 5"),
        ('[[axis]]\nkey = "policy.kind"\nvalues = ["gp"]\n', "missing required key 'base'"),
        (B + '[[axis]]\nkey = "base"\nvalues = ["nothing_here"]\n',
         "no such scenario 'nothing_here'"),
        (B + '[[axis]]\nkey = "base"\nlinspace = [0, 1, 2]\n', "base takes scenario names"),
        (B + '[[axis]]\nkey = "base"\nvalues = [3]\n', "base: expected a scenario name"),
        (B + '[[axis]]\nset = [{ policy.kind = "gp" }]\nlabels = ["a", "b"]\n',
         "labels: expected 1 non-empty strings"),
        (B + '[[axis]]\nkey = "policy.kind"\nset = [{ policy.kind = "gp" }]\n',
         "set takes the place of key"),
        (B + 'study = "frontier"\n[[axis]]\nkey = "policy.kind"\nvalues = ["gp"]\n',
         "reads an axis named 'policy'"),
    ],
)  # fmt: skip
def test_bad_frontier_axes_are_one_line_errors_naming_the_key(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=message) as caught:
        resolve(load_sweep(path), tmp_path / "runs")
    assert "\n" not in str(caught.value) and str(path) in str(caught.value)


# --- the table against the runs ----------------------------------------------------------


def test_the_stiff_axis_is_the_demonstrated_motion_x3_in_the_lift_and_x2_in_the_carry():
    """The paper's Fig. 5 pushes at 1.5 s (lift: the hand rises along x3) and 5.5 s (carry:
    along x2): on every bundled demonstration the axis of the largest demonstrated speed
    there is x3, then x2, and it is the speed's largest by far."""
    variants = resolve(load_sweep("frontier"), Path("/nonexistent/runs"))
    for i in range(5):
        variant = next(
            v for v in variants
            if v.scenario.demonstration_paths()[0].name == f"transport_demo_{i}.npz"
        )  # fmt: skip
        assert stiff_axis(variant, 1.5) == "x3" and stiff_axis(variant, 5.5) == "x2"
        demo = load_demonstration(variant.scenario.demonstration_paths()[0])
        t = demo.time - demo.time[0]
        lift = np.abs(demo.xd[np.searchsorted(t, 1.5)])
        assert lift[2] > 10.0 * max(lift[0], lift[1])


def test_the_frontier_table_equals_each_run_of_its_scenario(reduced):
    """Oracle: each variant run alone (``wam_mic.run`` of the scenario built by hand, its
    unperturbed twin simulated as ``wam-mic run`` does) gives the summary the sweep
    recorded, number for number, and the frontier table's numbers are those summaries'.
    The sweep's workers skip the twin (no recordings): the numbers do not change."""
    sweep, variants, out, code = reduced
    assert code == 0
    rows = table_rows(sweep, variants, out / "runs")
    table = {(r["policy"], r["demonstration"]): r for r in frontier_rows(sweep, variants, rows)}
    assert len(table) == 4
    import json

    for variant in variants:
        labels = variant.columns(sweep.axes)
        alone = run(oracle(labels["experiment"], labels["demonstration"],
                           POLICIES[labels["policy"]]))  # fmt: skip
        recorded = json.loads((out / "runs" / variant.hash / "summary.json").read_text())
        assert recorded["status"] == alone.summary["status"]
        mine, theirs = flatten(alone.summary), flatten(recorded)
        assert set(mine) == set(theirs)
        for key, value in mine.items():
            if key in TIMING:
                continue
            if isinstance(value, float):
                assert math.isclose(theirs[key], value, rel_tol=1e-9, abs_tol=1e-12), key
            else:
                assert theirs[key] == value, key
        row = table[(labels["policy"], labels["demonstration"])]
        s = alone.summary
        kind = variant.scenario.policy.kind
        if labels["experiment"] == "transport":
            assert row["rms_mm"] == pytest.approx(1e3 * s["tracking"]["rms_position_m"]["norm"])
        elif labels["experiment"] == "perturbation":
            assert alone.unperturbed is not None  # the plain run simulated its twin
            for k, pulse in enumerate(s["perturbations"]):
                response = pulse["response_deviation_m"]
                stiff = row[f"pulse{k}.stiff_axis"]
                soft = min(v for a, v in response.items() if a != stiff)
                assert row[f"pulse{k}.stiff_mm"] == pytest.approx(1e3 * response[stiff])
                assert row[f"pulse{k}.soft_min_mm"] == pytest.approx(1e3 * soft)
        else:
            holds = {h["name"]: h for h in s["human"]["holds"]}
            for point in s["uncertainty"]["points"][kind]:
                name = point["name"]
                assert row[f"{name}.stiffness"] == pytest.approx(max(point["stiffness"].values()))
                assert row[f"{name}.force_N"] == pytest.approx(holds[name]["magnitude_N"])
    # the constant baseline's stiffness is its preset wherever the hand is
    assert table[("constant, stiff", 3)]["p3.stiffness"] == pytest.approx(200.0)


def test_the_unperturbed_twin_changes_no_number_of_the_summary():
    """``run(unperturbed=False)``, as a sweep's worker runs a variant without recordings:
    the same summary as the plain run, no twin."""
    from wam_mic.experiments.scenario import PerturbationConfig

    scenario = load_scenario("transport_unit_mass")
    pulse = PerturbationConfig(start=0.3, duration=0.05, force=(-20.0, 0.0, 0.0))
    scenario = dataclasses.replace(scenario, duration=1.0, perturbations=(pulse,))
    plain, skipped = run(scenario), run(scenario, unperturbed=False)
    assert plain.unperturbed is not None and skipped.unperturbed is None
    a, b = flatten(plain.summary), flatten(skipped.summary)
    assert {k: v for k, v in a.items() if k not in TIMING} == {
        k: v for k, v in b.items() if k not in TIMING
    }


def test_the_sweep_command_writes_the_frontier_table_and_figure(reduced):
    _, _, out, _ = reduced
    for name in ("frontier.csv", "frontier.md", "figures/frontier.png", "figures/frontier.svg"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    csv = (out / "frontier.csv").read_text().splitlines()
    assert len(csv) == 1 + 4 and "rms_mm" in csv[0] and "p3.force_N" in csv[0]
    markdown = (out / "frontier.md").read_text()
    assert "| GP |" in markdown and "| constant, stiff |" in markdown


def test_no_figures_writes_the_frontier_table_and_removes_its_earlier_figure(
    reduced, tmp_path, capsys
):
    _, _, swept, _ = reduced
    listed = json.loads((swept / "sweep.json").read_text())["derived"]
    assert {"figures/frontier.png", "figures/frontier.svg"} <= set(listed)
    assert all((swept / name).is_file() for name in listed)
    out = tmp_path / "out"
    shutil.copytree(swept, out, symlinks=True)
    path = swept.parent / "frontier_reduced.toml"
    assert cli_main(["sweep", str(path), "--out", str(out), "--workers", "1", "--no-figures"]) == 0
    printed = capsys.readouterr().out
    assert "0 run, 12 done before" in printed
    # the printout names every table it wrote, the study's too
    wrote = "results.parquet, results.csv, frontier.csv, frontier.md, 0 figure(s)"
    assert f"wrote into {out}: {wrote}; removed 7 earlier figure(s) not drawn again\n" in printed
    assert (out / "frontier.csv").read_text() == (swept / "frontier.csv").read_text()
    assert (out / "frontier.md").read_text() == (swept / "frontier.md").read_text()
    assert not (out / "figures").exists()
    assert json.loads((out / "sweep.json").read_text())["derived"] == [
        "frontier.csv",
        "frontier.md",
    ]


def test_an_interrupted_resume_removes_the_earlier_frontier(reduced, tmp_path, monkeypatch):
    """Stopped before any run returned: the results table is written again, and what the
    earlier table gave (the frontier's table and figure) is gone, not left beside it."""
    import wam_mic.sweeps.executor as executor

    sweep, _, swept, _ = reduced
    out = tmp_path / "out"
    shutil.copytree(swept, out, symlinks=True)

    def stopped(*_args):
        raise KeyboardInterrupt
        yield  # a generator, as the pool's runner is

    monkeypatch.setattr(executor, "run_local", stopped)
    report = execute(sweep, resolve(sweep, out / "runs"), out, workers=1, progress=False)
    assert report.interrupted
    assert {p.name for p in report.removed} >= {"frontier.csv", "frontier.md", "frontier.png"}
    assert not (out / "frontier.csv").exists() and not (out / "frontier.md").exists()
    assert not (out / "figures").exists()
    assert json.loads((out / "sweep.json").read_text())["derived"] == []
    assert (out / "results.csv").read_text() == (swept / "results.csv").read_text()


# --- the Pareto front and the figure -----------------------------------------------------


def brute_force_front(points):
    """Every point that no other dominates (both coordinates minimised), by comparing each
    pair."""

    def dominates(a, b):
        return a[0] <= b[0] and a[1] <= b[1] and (a[0] < b[0] or a[1] < b[1])

    finite = [i for i, p in enumerate(points) if all(math.isfinite(v) for v in p)]
    return sorted(i for i in finite if not any(dominates(points[j], points[i]) for j in finite))


def test_the_pareto_front_is_what_a_brute_force_check_finds():
    rng = np.random.default_rng(7)
    for trial in range(300):
        n = int(rng.integers(1, 12))
        # small integers: ties in x, in y and equal points are common
        points = [tuple(float(v) for v in rng.integers(0, 5, size=2)) for _ in range(n)]
        if trial % 5 == 0:
            points[0] = (math.nan, 0.0)
        front = pareto_front(points)
        assert sorted(front) == brute_force_front(points), points
        xs = [points[i][0] for i in front]
        assert xs == sorted(xs)


SYNTHETIC = [
    {"policy": p, "demonstration": d, "status": "ok", "rms_mm": rms, "p3.stiffness": k,
     "p3.force_N": f}
    for p, d, rms, k, f in [
        ("A", 0, 2.0, 0.1, 3.0), ("A", 1, 3.0, 0.12, 5.0), ("A", 2, 2.5, 0.11, 4.0),
        ("B", 0, 1.0, 200.0, 40.0), ("B", 1, 1.2, 200.0, 41.0), ("B", 2, 1.1, 200.0, 42.0),
        ("C", 0, 5.0, 30.0, 9.0), ("C", 1, 6.0, 29.0, 9.5), ("C", 2, 7.0, 31.0, 10.0),
    ]
]  # fmt: skip
"""Three policies over three demonstrations: A compliant, B stiff and accurate, C neither."""


def test_the_frontier_figure_draws_each_policy_its_spread_and_the_front():
    figure = frontier_figure(SYNTHETIC, 3)
    panels = figure.axes
    assert len(panels) == 2  # stiffness at p3, and the human's force there
    for panel, column in zip(panels, ("p3.stiffness", "p3.force_N"), strict=True):
        bars = panel.containers
        assert len(bars) == 3
        points = policy_points(SYNTHETIC, column)
        for container, point in zip(bars, points, strict=True):
            data, _, (xbar, ybar) = container.lines
            x, y = data.get_data()
            assert (x[0], y[0]) == pytest.approx((point.x[0], point.y[0]))  # the medians
            segment = xbar.get_segments()[0]  # from the least to the largest RMS
            assert sorted(segment[:, 0]) == pytest.approx([point.x[1], point.x[2]])
            segment = ybar.get_segments()[0]
            assert sorted(segment[:, 1]) == pytest.approx([point.y[1], point.y[2]])
        (front,) = [ln for ln in panel.get_lines() if ln.get_label() == FRONT]
        medians = [(p.x[0], p.y[0]) for p in points]
        expected = pareto_front(medians)
        # from the panel's top down through each front point (ringed), then to its right edge
        xs, ys = list(front.get_xdata()), list(front.get_ydata())
        assert xs[1:-1] == pytest.approx([medians[i][0] for i in expected])
        assert ys[1:-1] == pytest.approx([medians[i][1] for i in expected])
        assert (xs[0], ys[0]) == pytest.approx((xs[1], panel.get_ylim()[1]))
        assert (xs[-1], ys[-1]) == pytest.approx((panel.get_xlim()[1], ys[-2]))
        assert front.get_drawstyle() == "steps-post"
        assert [points[i].policy for i in expected] == ["B", "A"]  # C is dominated
        assert panel.get_xscale() == "log"
    assert "[N/m]" in panels[0].get_ylabel() and "p3" in panels[0].get_ylabel()
    assert "[N]" in panels[1].get_ylabel() and panels[1].get_xlabel().endswith("[mm]")
    legend = [t.get_text() for t in figure.legends[0].get_texts()]
    assert legend == ["A", "B", "C", FRONT]
    assert "min to max" in figure.get_suptitle()
