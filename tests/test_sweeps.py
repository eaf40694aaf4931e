"""Sweeps: sweep files resolve into validated variants; the runs, the table, resume, SIGINT,
failures, and the same results whatever the backend and the number of workers."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import tomli_w

from wam_mic.cli import main as cli_main
from wam_mic.errors import InputError
from wam_mic.experiments import load_scenario
from wam_mic.sweeps import bundled_sweeps, flatten, load_sweep, read_table, resolve
from wam_mic.sweeps import worker as sweep_worker
from wam_mic.sweeps.executor import demonstration_bundle, execute, record
from wam_mic.sweeps.table import rows as table_rows
from wam_mic.sweeps.table import to_arrow


def main(argv: list[str]) -> int:
    """``wam-mic sweep ARGV``, in this process; its exit code."""
    return cli_main(["sweep", *argv])


if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

TIMING = {"elapsed_s", "wall_time_s", "real_time_factor"}
"""Columns that measure the machine, not the run."""


def unit_mass_base(folder: Path, **changes) -> Path:
    """``transport_unit_mass`` cut to 1 s, written into ``folder`` (its demonstrations as
    ``bundled:`` paths so that they resolve from there)."""
    repo = Path(__file__).resolve().parents[1]
    table = tomllib.loads((repo / "scenarios" / "transport_unit_mass.toml").read_text())
    table["duration"] = 1.0
    table["demonstrations"]["files"] = [f"bundled:{f}" for f in table["demonstrations"]["files"]]
    table.update(changes)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "base.toml"
    path.write_text(tomli_w.dumps(table))
    return path


def write_sweep(folder: Path, text: str, name: str = "sweep.toml") -> Path:
    unit_mass_base(folder)
    path = folder / name
    path.write_text(text)
    return path


SMALL = """
base = "base.toml"
[[axis]]
key = "policy.lambda_R"
values = [0.05, 0.2]
[[axis]]
key = "policy.kind"
values = ["gp", "gmm"]
"""
"""Four unit-mass variants: one numeric axis, one categorical."""


def same_results(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b)
    for row_a, row_b in zip(a, b, strict=True):
        assert set(row_a) == set(row_b)
        differ = [k for k in row_a if k not in TIMING and row_a[k] != row_b[k]]
        assert not differ, f"variant {row_a['variant']}: {differ[:5]}"


# --- the sweep file and its variants ------------------------------------------------------


def test_grid_takes_every_combination_and_repeats_count_seeds(tmp_path):
    sweep = load_sweep(
        write_sweep(
            tmp_path, SMALL.replace('base = "base.toml"', 'base = "base.toml"\nrepeats = 2')
        )
    )
    variants = resolve(sweep, tmp_path / "out" / "runs")
    assert len(variants) == 2 * 2 * 2
    combos = [(v.scenario.policy.lambda_R, v.scenario.policy.kind, v.seed) for v in variants]
    assert combos[:4] == [(0.05, "gp", 0), (0.05, "gp", 1), (0.05, "gmm", 0), (0.05, "gmm", 1)]
    assert combos[-1] == (0.2, "gmm", 1)
    assert [v.index for v in variants] == list(range(8))
    assert len({v.hash for v in variants}) == 8
    # the hash is that of scenario.toml's text and the seed, the same on every resolve
    first = variants[0]
    text = f"{first.toml}\n# seed {first.seed}\n"
    assert first.hash == hashlib.sha256(text.encode()).hexdigest()[:16]
    assert [v.hash for v in resolve(sweep, tmp_path / "out" / "runs")] == [v.hash for v in variants]
    assert tomllib.loads(first.toml)["seed"] == 0 and tomllib.loads(variants[1].toml)["seed"] == 1


def test_zip_takes_axes_together_and_spacings_give_their_values(tmp_path):
    path = write_sweep(
        tmp_path,
        """
base = "base.toml"
mode = "zip"
[[axis]]
key = "policy.lambda_R"
logspace = [0.01, 1.0, 3]
[[axis]]
key = "policy.length_scale"
linspace = [0.05, 0.15, 3]
[[axis]]
key = "policy.n_components"
linspace = [2, 4, 3]
""",
    )
    sweep = load_sweep(path)
    assert sweep.axes[0].values == (0.01, 0.1, 1.0) and sweep.axes[0].spacing == "log"
    assert sweep.axes[1].values == (0.05, 0.1, 0.15)
    assert sweep.axes[2].values == (2, 3, 4)  # integers where every value is one
    policies = [v.scenario.policy for v in resolve(sweep, tmp_path / "runs")]
    assert [(p.lambda_R, p.length_scale, p.n_components) for p in policies] == [
        (0.01, 0.05, 2),
        (0.1, 0.1, 3),
        (1.0, 0.15, 4),
    ]


def test_list_items_by_index_several_keys_and_along(tmp_path):
    base = unit_mass_base(
        tmp_path, perturbations=[{"start": 0.2, "duration": 0.05}, {"start": 0.6, "duration": 0.05}]
    )
    (tmp_path / "one.toml").write_text(
        f'base = "{base.name}"\n[[axis]]\nkey = "perturbations.1.force"\nvalues = [[-10.0, 0, 0]]\n'
    )
    (pulse,) = resolve(load_sweep(tmp_path / "one.toml"), tmp_path / "runs")
    assert pulse.scenario.perturbations[0].force == (-50.0, -50.0, -50.0)  # the default
    assert pulse.scenario.perturbations[1].force == (-10.0, 0.0, 0.0)
    (tmp_path / "both.toml").write_text(
        f"""
base = "{base.name}"
[[axis]]
name = "push"
key = ["perturbations.0.force", "perturbations.1.force"]
values = [10.0, 100.0]
along = [[-1, 0, 0], [0, 0, -2]]
"""
    )
    sweep = load_sweep(tmp_path / "both.toml")
    variants = resolve(sweep, tmp_path / "runs")
    forces = [v.scenario.perturbations[0].force for v in variants]
    assert forces == [(-10.0, 0, 0), (-100.0, 0, 0), (0, 0, -10.0), (0, 0, -100.0)]
    assert all(
        v.scenario.perturbations[1].force == v.scenario.perturbations[0].force for v in variants
    )
    columns = variants[2].columns(sweep.axes)
    assert columns["push"] == "[0.0, 0.0, -10.0]" and columns["push.2"] == -10.0
    assert columns["push.magnitude"] == 10.0 and columns["push.direction"] == "[0.0, 0.0, -2.0]"


@pytest.mark.parametrize(
    ("sweep_text", "message"),
    [
        ('base = "base.toml"\nbogus = 1\n', "unknown key 'bogus'"),
        ('base = "nowhere.toml"\n', "base: no such scenario file"),
        ('base = "base.toml"\nrepeats = 0\n', "repeats: expected an integer >= 1"),
        ('base = "base.toml"\nmode = "cross"\n', "mode: 'cross' is not one of"),
        (
            'base = "base.toml"\n[[axis]]\nkey = "seed"\nvalues = [1]\nlinspace = [0, 1, 2]\n',
            "axis 1 (seed): needs exactly one of values, linspace, logspace",
        ),
        (
            'base = "base.toml"\n[[axis]]\nkey = "policy.lambda_R"\nlogspace = [0, 1, 3]\n',
            "logspace: a and b are the end values and must be > 0",
        ),
        (
            'base = "base.toml"\nmode = "zip"\n[[axis]]\nkey = "seed"\nvalues = [1, 2]\n'
            '[[axis]]\nkey = "duration"\nvalues = [1.0]\n',
            "mode = 'zip' takes axes of equal length",
        ),
        (
            'base = "base.toml"\n[[axis]]\nkey = "seed"\nvalues = [1, 2]\n'
            '[[axis]]\nkey = "policy.kindd"\nvalues = ["gp"]\n',
            (
                "axis 2 (policy.kindd), variant 0 (seed=1, policy.kindd=gp): ",
                "base.toml: policy: unknown key 'kindd'",
            ),
        ),
        (
            'base = "base.toml"\n[[axis]]\nkey = "policy.lambda_R"\nvalues = [0.1, -1.0]\n'
            '[[axis]]\nkey = "policy.kind"\nvalues = ["gp", "svm"]\n',
            "axis 2 (policy.kind), variant 1 (policy.lambda_R=0.1, policy.kind=svm)",
        ),
        (
            'base = "base.toml"\n[[axis]]\nname = "status"\nkey = "description"\nvalues = ["ok"]\n',
            "axis 1 (status): 'status' is a column of every sweep's table",
        ),
        (
            'base = "base.toml"\nrepeats = 2\n[[axis]]\nkey = "seed"\nvalues = [0, 1]\n',
            "axis 1 (seed): 'seed' is a column of every sweep's table",
        ),
        (
            'base = "base.toml"\n[[axis]]\nkey = "perturbations.0.force"\nvalues = [[1, 0, 0]]\n',
            "perturbations: no such list to index",
        ),
        (
            'base = "base.toml"\n[[axis]]\nkey = "demonstrations.files.7"\nvalues = ["x.npz"]\n',
            "demonstrations.files has 5 item(s); no item '7'",
        ),
    ],
)
def test_bad_sweep_input_names_the_key_axis_and_variant(tmp_path, sweep_text, message):
    path = write_sweep(tmp_path, sweep_text)
    with pytest.raises(InputError) as error:
        resolve(load_sweep(path), tmp_path / "out" / "runs")
    for fragment in (message,) if isinstance(message, str) else message:
        assert fragment in str(error.value)
    assert str(path) in str(error.value) and "\n" not in str(error.value)


def test_an_axis_on_the_seed_alone_is_the_seed_column(tmp_path):
    path = write_sweep(tmp_path, 'base = "base.toml"\n[[axis]]\nkey = "seed"\nvalues = [4, 9]\n')
    sweep = load_sweep(path)
    variants = resolve(sweep, tmp_path / "out" / "runs")
    assert [v.columns(sweep.axes)["seed"] for v in variants] == [v.seed for v in variants] == [4, 9]


def test_the_bundled_sweeps_resolve(tmp_path):
    sweeps = {path.stem: load_sweep(path) for path in bundled_sweeps()}
    assert set(sweeps) == {"push_magnitude", "hyperparameters", "frontier"}  # frontier's:
    # tests/test_frontier.py
    push = resolve(sweeps["push_magnitude"], tmp_path / "push" / "runs")
    assert len(push) == 6 * 3 * 2 and {v.scenario.plant.kind for v in push} == {"arm"}
    magnitudes = sorted({max(abs(f) for f in v.scenario.perturbations[0].force) for v in push})
    assert magnitudes[0] == 10.0 and magnitudes[-1] == 200.0 and {50.0, 100.0} <= set(magnitudes)
    for v in push:  # one axis at a time, the same push in the lift and the carry
        lift, carry = v.scenario.perturbations
        assert (lift.start, carry.start) == (1.5, 5.5) and lift.force == carry.force
        assert sum(f != 0 for f in lift.force) == 1
    assert {v.scenario.policy.kind for v in push} == {"gp", "gmm"}
    hyper = resolve(sweeps["hyperparameters"], tmp_path / "hyper" / "runs")
    assert len(hyper) == 25 and {v.scenario.name for v in hyper} == {"transport"}
    assert 0.1 in {v.scenario.policy.lambda_R for v in hyper}
    assert 0.1 in {v.scenario.policy.length_scale for v in hyper}
    assert load_sweep("push_magnitude").path == sweeps["push_magnitude"].path  # by name


def test_dry_run_validates_and_writes_nothing(tmp_path, capsys):
    path = write_sweep(tmp_path, SMALL)
    assert main([str(path), "--out", str(tmp_path / "out"), "--dry-run"]) == 0
    assert "4 variants valid" in capsys.readouterr().out
    assert not (tmp_path / "out").exists()


def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys):
    path = write_sweep(tmp_path, SMALL.replace('"gmm"]', '"gmm", "svm"]'))
    assert main([str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "axis 2 (policy.kind), variant 2" in err
    assert not (tmp_path / "out").exists()
    assert main([str(tmp_path / "none.toml")]) == 2
    assert main([str(path), "--workers", "0", "--out", str(tmp_path / "out")]) == 2
    assert main([str(path), "--address", "x:1", "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()


# --- the table ----------------------------------------------------------------------------


def test_flatten_names_every_number_generically():
    summary = {
        "scenario": "s",
        "seed": 3,
        "parameters": {"policy": {"lambda_R": 0.1}},
        "versions": {"numpy": "2"},
        "stochastic": False,
        "tracking": {"rms_position_m": {"x1": 1e-3, "norm": 2e-3}},
        "perturbations": [
            {"start_s": 1.5, "force_N": [-50.0, 0.0, 0.0], "max_deviation_m": {"x2": 0.01}},
            {"start_s": 5.5, "recovery_s": 0.4, "max_deviation_m": {"x2": 0.02}},
        ],
        "uncertainty": {"points": {"gp": [{"name": "p1", "stiffness": {"x2": 1.1}}]}},
        "torques": None,
        "limits": {"min_joint_margin_rad": 0.2},  # keys others add appear as they are
        "real_time_factor": 12.0,
    }
    assert flatten(summary) == {
        "stochastic": False,
        "tracking.rms_position_m.x1": 1e-3,
        "tracking.rms_position_m.norm": 2e-3,
        "perturbations.0.start_s": 1.5,
        "perturbations.0.force_N.0": -50.0,
        "perturbations.0.force_N.1": 0.0,
        "perturbations.0.force_N.2": 0.0,
        "perturbations.0.max_deviation_m.x2": 0.01,
        "perturbations.1.start_s": 5.5,
        "perturbations.1.recovery_s": 0.4,
        "perturbations.1.max_deviation_m.x2": 0.02,
        "uncertainty.points.gp.p1.stiffness.x2": 1.1,
        "limits.min_joint_margin_rad": 0.2,
        "real_time_factor": 12.0,
    }


def test_columns_are_typed_by_their_values():
    table = to_arrow(
        [
            {"variant": 0, "status": "ok", "a": 1, "b": 1, "c": True, "d": "x"},
            {"variant": 1, "status": "error", "a": 2, "b": 2.5, "d": 3, "e": 1.0},
        ]
    )
    types = {field.name: str(field.type) for field in table.schema}
    assert types["a"] == "int64" and types["b"] == "double" and types["c"] == "bool"
    assert types["d"] == "string" and table.column("d").to_pylist() == ["x", "3"]
    assert table.column("e").to_pylist() == [None, 1.0] and types["hash"] == "string"


# --- running -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    """The four unit-mass variants, run once on two local workers through the command."""
    folder = tmp_path_factory.mktemp("sweep")
    path = write_sweep(folder, SMALL)
    out = folder / "out"
    started = time.perf_counter()
    code = main([str(path), "--out", str(out), "--workers", "2"])
    return path, out, code, time.perf_counter() - started


def test_a_sweep_writes_each_run_the_table_and_figures(small_sweep):
    path, out, code, _ = small_sweep
    assert code == 0
    sweep = load_sweep(path)
    variants = resolve(sweep, out / "runs")
    rows = read_table(out / "results.parquet")
    assert [r["variant"] for r in rows] == [0, 1, 2, 3]
    for variant, row in zip(variants, rows, strict=True):
        run_dir = out / "runs" / variant.hash
        assert (run_dir / "scenario.toml").read_text() == variant.toml
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["seed"] == row["seed"] == 0 and row["status"] == "ok"
        assert summary["parameters"]["policy"]["kind"] == row["policy.kind"]
        assert summary["demonstrations"][0]["path"] == "bundled:data/transport_demo_0.npz"
        # the run's scenario.toml reproduces the variant
        assert load_scenario(run_dir / "scenario.toml").policy == variant.scenario.policy
        assert row["tracking.rms_position_m.x2"] == summary["tracking"]["rms_position_m"]["x2"]
        assert row["uncertainty.points.gp.p1.stiffness.x2"] > 0 and row["elapsed_s"] > 0
        assert not (run_dir / "recording.rrd").exists()
    assert rows[0]["policy.lambda_R"] == 0.05 and rows[1]["policy.kind"] == "gmm"
    assert "uncertainty.points.gmm.p3.damping.x3" in rows[0]
    csv_lines = (out / "results.csv").read_text().splitlines()
    assert len(csv_lines) == 5 and csv_lines[0].startswith('"variant","hash","repeat","seed"')
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figures == ["gains.max_stiffness.png", "tracking.rms_position_m.png"]
    report = json.loads((out / "sweep.json").read_text())
    assert report["ran"] == 4 and report["runs_per_minute"] > 0
    assert report["steady_runs_per_minute"] > 0
    # the loop-only bound: the runs' loop times (their summaries') over the two workers, all
    # but the first run to return (whose loop ran cold), as the steady throughput counts them
    loops = [json.loads((out / "runs" / v.hash / "summary.json").read_text()) for v in variants]
    loops_s = [s["wall_time_s"] for s in loops]
    assert report["steady_loop_s"] in [pytest.approx(sum(loops_s) - t, rel=1e-9) for t in loops_s]
    bound = 60.0 * 3 * 2 / report["steady_loop_s"]
    assert report["loop_bound_runs_per_minute"] == pytest.approx(bound, rel=1e-12)
    ratio = report["steady_runs_per_minute"] / bound
    assert report["loop_bound_ratio"] == pytest.approx(ratio, rel=1e-12)
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


def test_the_printout_reports_the_share_of_the_loop_only_bound(tmp_path, capsys):
    """3 runs on 2 workers, returned at 1 s and 3 s: 2 runs in 2 s once up (60 a minute);
    the loops of those 2 took 2 s in all: a bound of 2 runs per 1 s on 2 workers (120 a
    minute): 50 %."""
    from wam_mic.sweeps.cli import _print_report
    from wam_mic.sweeps.executor import SweepReport

    common = dict(out_dir=tmp_path, variants=3, skipped=0, ran=3, statuses={"ok": 3},
                  failures=(), interrupted=False, elapsed_s=4.0, backend="local", workers=2,
                  first_result_s=1.0, last_result_s=3.0)  # fmt: skip
    report = SweepReport(**common, steady_loop_s=2.0)
    assert report.loop_bound_runs_per_minute == pytest.approx(120.0)
    assert report.loop_bound_ratio == pytest.approx(0.5)
    _print_report("s", report)
    assert "60.0 once the workers were up = 50% of the loop-only bound (120.0" in (
        capsys.readouterr().out
    )
    _print_report("s", SweepReport(**common))  # a run without a loop time: no ratio
    assert "bound" not in capsys.readouterr().out


def test_a_variant_runs_as_in_process(small_sweep):
    """The worker's run equals a run of the variant's scenario here (to rounding: BLAS
    threads differ), its summary naming the demonstrations as the scenario does."""
    from wam_mic.experiments import run

    path, out, _, _ = small_sweep
    variant = resolve(load_sweep(path), out / "runs")[1]
    here = run(variant.scenario).summary
    there = json.loads((out / "runs" / variant.hash / "summary.json").read_text())
    assert there["parameters"] == json.loads(json.dumps(here["parameters"]))
    assert there["demonstrations"] == here["demonstrations"]
    for key, value in flatten(here).items():
        if key not in TIMING and isinstance(value, float):
            assert math.isclose(flatten(there)[key], value, rel_tol=1e-9, abs_tol=1e-12), key


def test_resume_skips_what_is_done_and_one_worker_gives_the_same(small_sweep):
    path, out, _, _ = small_sweep
    sweep = load_sweep(path)
    variants = resolve(sweep, out / "runs")
    before = read_table(out / "results.parquet")
    report = execute(sweep, variants, out, workers=2, progress=False, figures=False)
    assert (report.ran, report.skipped) == (0, 4)
    assert read_table(out / "results.parquet") == before
    # a missing summary, and one marked interrupted, run again (on one worker); no other
    (out / "runs" / variants[0].hash / "summary.json").unlink()
    marked = out / "runs" / variants[3].hash / "summary.json"
    marked.write_text(json.dumps({**json.loads(marked.read_text()), "status": "interrupted"}))
    untouched = (out / "runs" / variants[1].hash / "summary.json").stat().st_mtime_ns
    report = execute(sweep, variants, out, workers=1, progress=False, figures=False)
    assert (report.ran, report.skipped) == (2, 2)
    assert (out / "runs" / variants[1].hash / "summary.json").stat().st_mtime_ns == untouched
    same_results(read_table(out / "results.parquet"), before)


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray instance of two CPUs for this module's Ray tests, started as
    ``execute`` starts one (:func:`~wam_mic.sweeps.executor._ray_connect`); ``execute`` runs
    on a Ray that is initialised already and leaves it running, so the tests share its
    processes. Shut down after them."""
    if importlib.util.find_spec("ray") is None and not os.environ.get("CI"):
        pytest.skip("Ray is not installed (pip install '.[cluster]')")
    import ray

    from wam_mic.sweeps.executor import _ray_connect, _ray_shutdown

    names = ("RAY_USAGE_STATS_ENABLED", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "RAY_worker_niceness")
    saved = {name: os.environ.get(name) for name in names}
    assert _ray_connect(2, None)  # it started Ray
    try:
        yield ray
    finally:
        _ray_shutdown()
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    assert not ray.is_initialized()


def test_the_same_results_on_ray(small_sweep, tmp_path, local_ray):
    path, out, _, _ = small_sweep
    sweep = load_sweep(path)
    on_ray = tmp_path / "ray"
    variants = resolve(sweep, on_ray / "runs")[1:3]  # GMM and GP
    report = execute(
        sweep, variants, on_ray, backend="ray", workers=2, progress=False, figures=False
    )
    assert report.ran == 2 and report.statuses == {"ok": 2}
    same_results(read_table(on_ray / "results.parquet"), read_table(out / "results.parquet")[1:3])
    assert local_ray.is_initialized()  # a Ray it did not start is left running


def test_the_address_probe_accepts_a_ray_head(local_ray):
    """The probe (:func:`~wam_mic.sweeps.executor.check_address`) against a real Ray head's
    GCS port, where ``--address`` points a sweep."""
    from wam_mic.sweeps.executor import check_address

    check_address(local_ray.get_runtime_context().gcs_address, timeout_s=30)  # once greeted


def test_rays_own_refusal_at_an_address_is_one_line_quoting_it(monkeypatch):
    """What ``ray.init`` raises for an existing cluster (a token this machine lacks, say)
    becomes one :class:`InputError` line naming the address and Ray's first line."""
    if importlib.util.find_spec("ray") is None and not os.environ.get("CI"):
        pytest.skip("Ray is not installed (pip install '.[cluster]')")
    import ray

    from wam_mic.sweeps.executor import _ray_connect

    class AuthenticationError(Exception):
        pass

    def refuse(**_):
        raise AuthenticationError("Token authentication is enabled on this client.\nMore.")

    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")  # what _ray_connect sets, undone after
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", refuse)
    with pytest.raises(InputError) as error:
        _ray_connect(2, "head:6379")
    assert str(error.value) == (
        "--address head:6379: Ray could not connect (AuthenticationError: Token "
        "authentication is enabled on this client.)"
    )


def test_the_same_frontier_numbers_on_ray(tmp_path, local_ray):
    """The three runs of one policy and demonstration of the reduced frontier
    (tests/test_frontier.py) on Ray give the frontier row the local pool gave."""
    from test_frontier import REDUCED

    from wam_mic.sweeps.frontier import frontier_rows

    path = tmp_path / "frontier_reduced.toml"
    path.write_text(REDUCED)
    sweep = load_sweep(path)
    rows = {}
    for backend in ("local", "ray"):
        variants = resolve(sweep, tmp_path / backend / "runs")
        chosen = tuple(v for v in variants if v.columns(sweep.axes)["policy"] == "constant, stiff"
                       and v.columns(sweep.axes)["demonstration"] == 1)  # fmt: skip
        assert len(chosen) == 3
        report = execute(sweep, chosen, tmp_path / backend, backend=backend, workers=2,
                         progress=False, figures=False)  # fmt: skip
        assert report.ran == 3 and report.statuses == {"ok": 3}
        table = table_rows(sweep, chosen, tmp_path / backend / "runs")
        rows[backend] = frontier_rows(sweep, chosen, table)
    assert len(rows["ray"]) == 1 and rows["ray"] == rows["local"]


FUSSY = """
import numpy as np
from wam_mic.policy import ImpedanceCommand

class Fussy:
    def __init__(self, k):
        self.k = float(k)

    def fit(self, demonstrations):
        if self.k > 50.0:
            raise ValueError("k above 50 N/m is not learnt here")
        self.x = np.mean(demonstrations[0].x, axis=0)
        return self

    def __call__(self, hand):
        gain = self.k * np.eye(3)
        return ImpedanceCommand(x_des=self.x, xd_des=np.zeros(3), K_P=gain, K_V=0.2 * gain)
"""


def test_a_failing_variant_is_recorded_and_the_sweep_goes_on_with_recordings(tmp_path, capsys):
    """Every file is valid; one variant's plug-in refuses its parameters when it is fitted,
    in the worker: that variant is bad input, the other runs."""
    (tmp_path / "fussy.py").write_text(FUSSY)
    policy = {"kind": "python", "entry": "fussy.py:Fussy", "params": {"k": 20.0}}
    unit_mass_base(tmp_path, policy=policy)
    path = tmp_path / "sweep.toml"
    path.write_text(
        'base = "base.toml"\n[[axis]]\nkey = "policy.params.k"\nvalues = [20.0, 80.0]\n'
        '[[axis]]\nkey = "uncertainty.compare_baseline"\nvalues = [false]\n'
    )
    out = tmp_path / "out"
    assert main([str(path), "--out", str(out), "--workers", "2", "--recordings"]) == 3
    assert "variant 1" in capsys.readouterr().out
    ok, bad = read_table(out / "results.parquet")
    assert ok["status"] == "ok" and ok["error"] is None
    assert bad["status"] == "bad_input" and "k above 50 N/m is not learnt here" in bad["error"]
    assert "entry: 'fussy.py:Fussy'" in bad["error"]  # named as the scenario names it,
    assert "wam_mic_sweep_" not in bad["error"]  # not as the worker's copy
    assert bad["policy.params.k"] == 80.0 and bad["ticks"] is None
    summary = json.loads((out / "runs" / bad["hash"] / "summary.json").read_text())
    assert summary["status"] == "bad_input" and summary["error"] == bad["error"]
    # --recordings: the run's own figures and recording beside its summary
    assert (out / "runs" / ok["hash"] / "recording.rrd").stat().st_size > 0
    assert (out / "runs" / ok["hash"] / "figures" / "fig4_energy_stiffness_damping.png").is_file()
    assert not (out / "runs" / bad["hash"] / "recording.rrd").exists()


def test_errors_and_degraded_summaries_keep_their_status(tmp_path, monkeypatch):
    import wam_mic.experiments.runner as run_module

    sweep = load_sweep(write_sweep(tmp_path, SMALL))
    variants = resolve(sweep, tmp_path / "runs")
    bundle, entries = demonstration_bundle(variants[:1])
    task = sweep_worker.Task(variants[0].hash, "base", variants[0].toml, entries[variants[0].hash])

    def broken(scenario, **_):
        raise RuntimeError("the simulator\nblew up")

    monkeypatch.setattr(run_module, "run", broken)
    outcome = sweep_worker.run_task(task, bundle)
    assert (outcome.status, outcome.error) == ("error", "RuntimeError: the simulator blew up")

    reasons = ["3 ticks with a non-finite state", "policy x.py:P returned 2 invalid commands"]
    degraded_run = SimpleNamespace(
        summary={"status": "degraded", "ticks": 3, "status_reasons": reasons}
    )
    monkeypatch.setattr(run_module, "run", lambda scenario, **_: degraded_run)
    degraded = sweep_worker.run_task(task, bundle)
    assert degraded.status == "degraded"
    record(variants[0], outcome, tmp_path / "runs" / variants[0].hash)
    record(variants[1], degraded, tmp_path / "runs" / variants[1].hash)
    rows = table_rows(sweep, variants, tmp_path / "runs")
    assert [(r["status"], r.get("ticks")) for r in rows] == [("error", None), ("degraded", 3)]
    assert rows[0]["error"] == "RuntimeError: the simulator blew up"
    assert rows[1]["error"] == "; ".join(reasons)  # what the printout and results.csv say


def test_sigint_keeps_what_is_done_and_exits_130(tmp_path, terminal_command):
    path = write_sweep(
        tmp_path,
        'base = "base.toml"\n[[axis]]\nkey = "policy.lambda_R"\nlinspace = [0.05, 0.5, 40]\n',
    )
    out = tmp_path / "out"
    process = subprocess.Popen(
        terminal_command("wam_mic", "sweep", str(path), "--out", str(out), "--workers", "1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while len(list(out.glob("runs/*/summary.json"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stdout + stderr
    done = list(out.glob("runs/*/summary.json"))
    assert 2 <= len(done) < 40
    assert f"wam-mic: interrupted: {len(done)} of 40 variants finished" in stderr
    assert len(read_table(out / "results.parquet")) == len(done)
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


def test_one_short_wam_variant_runs_in_a_worker(tmp_path):
    """MuJoCo and Pinocchio in a pool worker, on the bundled perturbation scenario."""
    path = tmp_path / "wam.toml"
    path.write_text(
        'base = "perturbation"\n'
        '[[axis]]\nkey = "duration"\nvalues = [0.2]\n'
        '[[axis]]\nkey = "perturbations.0.start"\nvalues = [0.05]\n'
        '[[axis]]\nkey = "perturbations.1.start"\nvalues = [0.1]\n'
        '[[axis]]\nkey = "uncertainty.compare_baseline"\nvalues = [false]\n'
    )
    out = tmp_path / "out"
    assert main([str(path), "--out", str(out), "--workers", "1"]) == 0
    (row,) = read_table(out / "results.parquet")
    assert row["status"] == "ok" and 0.0 <= row["torques.saturated_fraction"] <= 1.0
    assert row["perturbations.0.max_deviation_m.x1"] > 0 and row["perturbations.1.start_s"] == 0.1
    assert len([c for c in row if c.startswith("torques.max_abs_Nm.")]) == 7


def test_a_task_leaves_no_copy_of_its_demonstrations(tmp_path, monkeypatch):
    """Each task's demonstration copies are removed when it ends, run or failed, on every
    backend (a pool worker forked from the forkserver, or a Ray worker, ends without running
    atexit)."""
    temporary = tmp_path / "tmp"
    temporary.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temporary))  # where mkdtemp writes
    sweep = load_sweep(write_sweep(tmp_path, SMALL))
    variants = resolve(sweep, tmp_path / "runs")
    bundle, entries = demonstration_bundle(variants[:1])
    task = sweep_worker.Task(variants[0].hash, "base", variants[0].toml, entries[variants[0].hash])
    assert sweep_worker.run_task(task, bundle).status == "ok"
    assert list(temporary.iterdir()) == []
    broken = {sha: (name, b"not a zip file") for sha, (name, _) in bundle.items()}
    outcome = sweep_worker.run_task(task, broken)
    assert outcome.status == "bad_input" and "not a readable NPZ" in outcome.error
    assert "wam_mic_sweep_" not in outcome.error  # named as the scenario names it
    assert list(temporary.iterdir()) == []
