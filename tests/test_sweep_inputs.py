"""Sweeps and their inputs: a result is reused only if every input is the same, errored
variants run again, a sweep's size is known (and bounded) before it is expanded,
``--out`` is never a folder of the user's, and the figures an invocation does not draw again
are removed (``--no-figures``, a stop, fewer metrics)."""

from __future__ import annotations

import hashlib
import json
import random
import shutil
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from test_sweeps import SMALL, TIMING, unit_mass_base, write_sweep

from wam_mic.cli import main as cli_main
from wam_mic.errors import InputError
from wam_mic.storage import MANIFEST, RUN_FIGURES, folder_lock
from wam_mic.sweeps import MAX_VARIANTS, check_size, load_sweep, read_table, resolve
from wam_mic.sweeps.executor import execute, input_changes, record, wam_mic_version
from wam_mic.sweeps.spec import Spaced, _round
from wam_mic.sweeps.worker import Outcome


def main(argv: list[str]) -> int:
    """``wam-mic sweep ARGV``, in this process; its exit code."""
    return cli_main(["sweep", *argv])


REPO = Path(__file__).resolve().parents[1]


def local_demos_sweep(folder: Path) -> Path:
    """Two unit-mass variants (GP, GMM) whose base reads demonstrations copied into
    ``folder/demos``, so that a test may replace one."""
    demos = folder / "demos"
    demos.mkdir(parents=True)
    files = []
    for i in range(5):
        shutil.copy(REPO / "scenarios" / "data" / f"transport_demo_{i}.npz", demos)
        files.append(f"demos/transport_demo_{i}.npz")
    base = unit_mass_base(folder)
    text = base.read_text().replace("bundled:data/", "demos/")
    base.write_text(text)
    path = folder / "sweep.toml"
    path.write_text('base = "base.toml"\n[[axis]]\nkey = "policy.kind"\nvalues = ["gp", "gmm"]\n')
    return path


def measured(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if k not in TIMING} for row in rows]


# --- a result is reused only if every input is the same ------------------------------------


def test_a_changed_demonstration_runs_its_variants_again_and_says_why(tmp_path, capsys):
    path = local_demos_sweep(tmp_path)
    out = tmp_path / "out"
    assert main([str(path), "--out", str(out), "--workers", "2"]) == 0
    before = read_table(out / "results.parquet")
    capsys.readouterr()
    # replace one demonstration with another; the sweep reads it (gp_uses = 1, playback 0)
    demo = tmp_path / "demos" / "transport_demo_0.npz"
    demo.write_bytes((tmp_path / "demos" / "transport_demo_3.npz").read_bytes())
    assert main([str(path), "--out", str(out), "--workers", "2"]) == 0
    stdout = capsys.readouterr().out
    changed = [line for line in stdout.splitlines() if "runs again" in line]
    assert len(changed) == 2, stdout
    assert all("demonstration demos/transport_demo_0.npz changed" in line for line in changed)
    assert "2 variants, 2 run, 0 done before" in stdout
    after = read_table(out / "results.parquet")
    # the table is that of the new file: a fresh --out gives the same, and not the old one
    fresh = tmp_path / "fresh"
    assert main([str(path), "--out", str(fresh), "--workers", "2"]) == 0
    assert measured(after) == measured(read_table(fresh / "results.parquet"))
    old_rms = [r["tracking.rms_position_m.norm"] for r in before]
    assert [r["tracking.rms_position_m.norm"] for r in after] != old_rms
    # each variant records what it ran with
    digest = hashlib.sha256(demo.read_bytes()).hexdigest()
    for row in after:
        facts = json.loads((out / "runs" / row["hash"] / "variant.json").read_text())
        inputs = facts["inputs"]
        assert inputs["demonstrations"][0] == {
            "file": "demos/transport_demo_0.npz",
            "sha256": digest,
        }
        assert inputs["seed"] == 0 and inputs["wam_mic"] == wam_mic_version()
        toml = (out / "runs" / row["hash"] / "scenario.toml").read_text()
        assert inputs["scenario_sha256"] == hashlib.sha256(toml.encode()).hexdigest()
    # and now nothing changed: nothing runs
    assert main([str(path), "--out", str(out), "--workers", "2"]) == 0
    stdout = capsys.readouterr().out
    assert "2 variants, 0 run, 2 done before" in stdout and "runs again" not in stdout


def test_another_version_or_no_recorded_inputs_runs_again(tmp_path, capsys):
    path = write_sweep(tmp_path, SMALL)
    out = tmp_path / "out"
    assert main([str(path), "--out", str(out), "--workers", "2", "--no-figures"]) == 0
    variants = resolve(load_sweep(path), out / "runs")
    older = out / "runs" / variants[1].hash / "variant.json"
    facts = json.loads(older.read_text())
    older.write_text(json.dumps({**facts, "inputs": {**facts["inputs"], "wam_mic": "0.0.1"}}))
    legacy = out / "runs" / variants[2].hash / "variant.json"
    legacy.write_text(json.dumps({k: v for k, v in facts.items() if k != "inputs"}))
    capsys.readouterr()
    assert main([str(path), "--out", str(out), "--workers", "2", "--no-figures"]) == 0
    stdout = capsys.readouterr().out
    assert "4 variants, 2 run, 2 done before" in stdout
    assert f"variant 1 ({variants[1].hash}) runs again: it was run by wam_mic 0.0.1" in stdout
    assert f"variant 2 ({variants[2].hash}) runs again: its variant.json records no" in stdout


def test_input_changes_name_what_differs():
    now = {
        "scenario_sha256": "a" * 64,
        "seed": 3,
        "demonstrations": [{"file": "d0.npz", "sha256": "b" * 64}],
        "wam_mic": "1.0",
    }
    assert input_changes(now, now) == []
    assert input_changes(None, now) == [
        "its variant.json records no inputs (it was run by an earlier wam_mic)"
    ]
    other = {**now, "seed": 4, "demonstrations": [{"file": "d0.npz", "sha256": "c" * 64}]}
    assert input_changes(other, now) == [
        "its seed was 4, it is 3",
        f"demonstration d0.npz changed (sha256 {'c' * 12} -> {'b' * 12})",
    ]
    assert input_changes({**now, "demonstrations": []}, now) == [
        "its list of demonstration files changed"
    ]


def test_errored_variants_run_again_on_resume(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, SMALL))
    out = tmp_path / "out"
    variants = resolve(sweep, out / "runs")
    first = execute(sweep, variants, out, workers=2, progress=False, figures=False)
    assert first.statuses == {"ok": 4}
    # variant 1 ended in error (a dead worker, say), variant 3 in bad input: only the error
    # runs again; bad input is the result of these inputs
    died = Outcome(variants[1].hash, "error", 0.0, None, "a worker process died")
    record(variants[1], died, out / "runs" / variants[1].hash)
    bad = Outcome(variants[3].hash, "bad_input", 0.0, None, "base.toml: no good")
    record(variants[3], bad, out / "runs" / variants[3].hash)
    lines: list[str] = []
    again = execute(
        sweep, variants, out, workers=2, progress=False, figures=False, say=lines.append
    )
    assert (again.ran, again.skipped, again.retried) == (1, 3, 1)
    assert again.statuses == {"ok": 3, "bad_input": 1}
    assert lines == ["  1 variant(s) that ended in error or were interrupted run again"]


def test_a_rerun_leaves_no_review_file_of_the_previous_run(tmp_path):
    sweep = load_sweep(write_sweep(tmp_path, SMALL))
    out = tmp_path / "out"
    (variant,) = resolve(sweep, out / "runs")[:1]
    run_dir = out / "runs" / variant.hash
    with_files = Outcome(variant.hash, "error", 0.0, None, "x", {"recording.rrd": b"old"})
    record(variant, with_files, run_dir)
    (run_dir / "figures").mkdir()
    (run_dir / "figures" / RUN_FIGURES["fig4"]).write_bytes(b"old")
    (run_dir / "figures" / "mine.png").write_bytes(b"a user's")
    record(variant, Outcome(variant.hash, "error", 0.0, None, "y"), run_dir)
    assert not (run_dir / "recording.rrd").exists()
    assert not (run_dir / "figures" / RUN_FIGURES["fig4"]).exists()
    assert (run_dir / "figures" / "mine.png").read_bytes() == b"a user's"  # not wam_mic's
    assert json.loads((run_dir / "summary.json").read_text())["error"] == "y"
    (run_dir / "figures" / "mine.png").unlink()
    (run_dir / "figures" / RUN_FIGURES["fig4"]).write_bytes(b"old")
    record(variant, Outcome(variant.hash, "error", 0.0, None, "z"), run_dir)
    assert not (run_dir / "figures").exists()  # emptied by wam_mic, so removed


def test_recordings_asked_of_a_sweep_done_without_them_run_it_again(tmp_path, capsys):
    path = write_sweep(tmp_path, SMALL)
    out = tmp_path / "out"
    argv = [str(path), "--out", str(out), "--workers", "2", "--no-figures"]
    assert main(argv) == 0
    before = measured(read_table(out / "results.parquet"))
    capsys.readouterr()
    assert main([*argv, "--dry-run", "--recordings"]) == 0
    assert capsys.readouterr().out.count("would run again: it has no recording") == 4
    assert main([*argv, "--recordings"]) == 0
    printed = capsys.readouterr().out
    assert printed.count("runs again: it has no recording, which --recordings asks for") == 4
    assert "4 run, 0 done before" in printed
    assert all((d / "recording.rrd").stat().st_size > 0 for d in (out / "runs").iterdir())
    assert measured(read_table(out / "results.parquet")) == before  # the same numbers
    assert main([*argv, "--recordings"]) == 0  # now done, with them
    assert "0 run, 4 done before" in capsys.readouterr().out


# --- the output folder ------------------------------------------------------------------


def test_out_holding_a_users_file_is_refused_and_left_alone(tmp_path, capsys):
    path = write_sweep(tmp_path, SMALL)
    mine = tmp_path / "mydata"
    mine.mkdir()
    (mine / "thesis.tex").write_text("chapter 1\n")
    assert main([str(path), "--out", str(mine), "--workers", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(mine) in err and "thesis.tex" in err
    assert [p.name for p in mine.iterdir()] == ["thesis.tex"]
    assert (mine / "thesis.tex").read_text() == "chapter 1\n"


@pytest.mark.parametrize("dry_run", [True, False])
def test_a_demonstration_no_run_could_read_is_refused_before_any_run(tmp_path, capsys, dry_run):
    path = local_demos_sweep(tmp_path)
    good = (tmp_path / "demos" / "transport_demo_1.npz").read_bytes()
    (tmp_path / "demos" / "cut.npz").write_bytes(good[:1000])  # a copy cut short
    path.write_text(
        'base = "base.toml"\n[[axis]]\nkey = "demonstrations.files"\n'
        'values = [["demos/transport_demo_0.npz"], ["demos/cut.npz"]]\n'
    )
    out = tmp_path / "out"
    assert main([str(path), "--out", str(out), *(["--dry-run"] if dry_run else [])]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.endswith(
        "cut.npz: not a readable NPZ demonstration (not a zip archive of .npy arrays)"
    ), err
    assert not out.exists()  # nothing run, nothing written


def test_a_sweep_folder_is_claimed_and_a_dry_run_claims_nothing(tmp_path, capsys):
    path = write_sweep(tmp_path, SMALL)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([str(path), "--out", str(empty), "--dry-run"]) == 0
    assert list(empty.iterdir()) == []
    assert main([str(path), "--out", str(empty), "--workers", "2", "--no-figures"]) == 0
    assert json.loads((empty / MANIFEST).read_text())["kind"] == "sweep"
    # its own: resumed
    assert main([str(path), "--out", str(empty), "--workers", "2", "--no-figures"]) == 0
    assert "0 run, 4 done before" in capsys.readouterr().out


# --- the figures describe the table beside them -------------------------------------------


@pytest.fixture(scope="module")
def swept(tmp_path_factory) -> tuple[Path, Path]:
    """The four unit-mass variants (SMALL), run once with their figures: the sweep file and
    the output folder, which each test copies before resuming into it."""
    folder = tmp_path_factory.mktemp("swept")
    path = write_sweep(folder, SMALL)
    assert main([str(path), "--out", str(folder / "out"), "--workers", "2"]) == 0
    return path, folder / "out"


def resumed(swept: tuple[Path, Path], tmp_path: Path) -> tuple[Path, Path]:
    """A copy of ``swept``'s folder in ``tmp_path``: a resume into it runs nothing."""
    path, out = swept
    copy = tmp_path / "out"
    shutil.copytree(out, copy, symlinks=True)
    return path, copy


def figure_files(out: Path) -> list[str]:
    return sorted(f"figures/{p.name}" for p in (out / "figures").iterdir())


def listed(out: Path) -> list[str]:
    return sorted(json.loads((out / "sweep.json").read_text())["derived"])


PLOTTED = [
    "figures/gains.max_stiffness.png",
    "figures/gains.max_stiffness.svg",
    "figures/tracking.rms_position_m.png",
    "figures/tracking.rms_position_m.svg",
]
"""SMALL's figures: its default metrics against its one numeric axis, PNG and SVG each."""


def test_no_figures_writes_the_tables_alone_and_says_so(tmp_path, capsys):
    path = write_sweep(tmp_path, SMALL)
    out = tmp_path / "out"
    assert main([str(path), "--out", str(out), "--workers", "2", "--no-figures"]) == 0
    stdout = capsys.readouterr().out
    assert f"wrote into {out}: results.parquet, results.csv, 0 figure(s)\n" in stdout
    assert not (out / "figures").exists()
    assert len(read_table(out / "results.parquet")) == 4
    assert len((out / "results.csv").read_text().splitlines()) == 5
    assert listed(out) == []


def test_sweep_json_lists_the_figures_written(swept, capsys):
    _, out = swept
    assert figure_files(out) == listed(out) == PLOTTED


def test_a_resume_without_figures_removes_the_earlier_ones_and_keeps_a_users(
    swept, tmp_path, capsys
):
    path, out = resumed(swept, tmp_path)
    (out / "figures" / "notes.txt").write_text("mine\n")
    (out / "figures" / "mine.png").write_bytes(b"my own figure")  # named like a figure
    assert main([str(path), "--out", str(out), "--workers", "1", "--no-figures"]) == 0
    stdout = capsys.readouterr().out
    assert "0 run, 4 done before" in stdout
    assert "0 figure(s); removed 2 earlier figure(s) not drawn again\n" in stdout
    assert figure_files(out) == ["figures/mine.png", "figures/notes.txt"]
    assert (out / "figures" / "mine.png").read_bytes() == b"my own figure"
    facts = json.loads((out / "sweep.json").read_text())
    assert facts["derived"] == [] and "removing" not in facts
    # figures/ goes once nothing is left in it, and a folder of only wam_mic's is still ours
    (out / "figures" / "notes.txt").unlink()
    (out / "figures" / "mine.png").unlink()
    assert main([str(path), "--out", str(out), "--workers", "1"]) == 0
    assert figure_files(out) == listed(out) == PLOTTED
    (out / "figures" / "gains.max_stiffness.svg").unlink()  # a user removed one
    assert main([str(path), "--out", str(out), "--workers", "1", "--no-figures"]) == 0
    assert "removed 2 earlier figure(s)" in capsys.readouterr().out  # two figures, 3 files
    assert not (out / "figures").exists()


def test_an_interrupted_resume_removes_the_earlier_figures(swept, tmp_path, monkeypatch):
    """Stopped before any run returned: the table is written again, and the figures of the
    earlier table are gone."""
    import wam_mic.sweeps.executor as executor

    path, out = resumed(swept, tmp_path)

    def stopped(*_args):
        raise KeyboardInterrupt
        yield  # a generator, as the pool's runner is

    monkeypatch.setattr(executor, "run_local", stopped)
    sweep = load_sweep(path)
    report = execute(sweep, resolve(sweep, out / "runs"), out, workers=1, progress=False)
    assert report.interrupted and report.files == (out / "results.parquet", out / "results.csv")
    assert sorted(f"figures/{p.name}" for p in report.removed) == PLOTTED
    assert not (out / "figures").exists() and listed(out) == []
    assert len(read_table(out / "results.parquet")) == 4


def test_a_resume_stopped_while_it_removes_figures_leaves_them_named(
    swept, tmp_path, monkeypatch, capsys
):
    """sweep.json names the figures being removed before the first goes, and "figures"
    only those written: stopped then, the next resume removes them."""
    path, out = resumed(swept, tmp_path)
    sweep = load_sweep(path)
    variants = resolve(sweep, out / "runs")
    unlink = Path.unlink

    def stopped(self, missing_ok=False):
        if self.parent == out / "figures":
            raise KeyboardInterrupt
        return unlink(self, missing_ok=missing_ok)

    with monkeypatch.context() as patched:
        patched.setattr(Path, "unlink", stopped)
        with pytest.raises(KeyboardInterrupt):
            execute(sweep, variants, out, workers=1, progress=False, figures=False)
    facts = json.loads((out / "sweep.json").read_text())
    assert facts["derived"] == [] and sorted(facts["removing"]) == PLOTTED
    assert figure_files(out) == PLOTTED
    assert main([str(path), "--out", str(out), "--workers", "1", "--no-figures"]) == 0
    assert "removed 2 earlier figure(s)" in capsys.readouterr().out
    assert not (out / "figures").exists()
    assert "removing" not in json.loads((out / "sweep.json").read_text())


def test_a_metric_no_longer_plotted_is_removed(swept, tmp_path, capsys):
    path, out = resumed(swept, tmp_path)
    fewer = tmp_path / "fewer.toml"  # the same variants, one metric plotted
    base = path.parent / "base.toml"
    fewer.write_text(
        SMALL.replace(
            'base = "base.toml"',
            f'base = {json.dumps(str(base))}\nmetrics = ["tracking.rms_position_m.*"]',
        )
    )
    assert main([str(fewer), "--out", str(out), "--workers", "1"]) == 0
    stdout = capsys.readouterr().out
    assert "0 run, 4 done before" in stdout
    assert "1 figure(s); removed 1 earlier figure(s) not drawn again\n" in stdout
    plotted = ["figures/tracking.rms_position_m.png", "figures/tracking.rms_position_m.svg"]
    assert figure_files(out) == listed(out) == plotted


def test_a_sweep_json_without_the_list_removes_nothing(swept, tmp_path, capsys):
    """An earlier wam_mic's sweep.json names no figure; nor does one naming other files."""
    path, out = resumed(swept, tmp_path)
    facts = json.loads((out / "sweep.json").read_text())
    del facts["derived"]
    (out / "sweep.json").write_text(json.dumps(facts))
    assert main([str(path), "--out", str(out), "--workers", "1", "--no-figures"]) == 0
    assert "removed" not in capsys.readouterr().out
    assert figure_files(out) == PLOTTED and listed(out) == []
    # names that are not a figure's in figures/ are never removed
    others = ["results.csv", "figures/../results.parquet", "../out/sweep.toml", "runs",
              "figures/sub/x.png", "/etc/hostname"]  # fmt: skip
    (out / "sweep.json").write_text(json.dumps({**facts, "derived": others, "removing": others}))
    assert main([str(path), "--out", str(out), "--workers", "1", "--no-figures"]) == 0
    assert "removed" not in capsys.readouterr().out
    assert figure_files(out) == PLOTTED
    assert (out / "results.csv").is_file() and (out / "results.parquet").is_file()


# --- the sweep's size ---------------------------------------------------------------------


def write_axes(folder: Path, axes: list[dict], name: str = "sized", **top) -> Path:
    unit_mass_base(folder)
    path = folder / f"{name}.toml"
    path.write_text(tomli_w.dumps({"base": "base.toml", **top, "axis": axes}))
    return path


def test_the_size_comes_from_the_axes_without_expanding_them(tmp_path):
    grid = write_axes(
        tmp_path,
        [
            {"key": "policy.lambda_R", "linspace": [0.01, 1.0, 100_000_000]},
            {"key": "policy.kind", "values": ["gp", "gmm"]},
            {
                "key": "perturbations.0.force",
                "logspace": [1.0, 100.0, 1000],
                "along": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            },
        ],
        repeats=2,
    )
    tracemalloc.start()
    sweep = load_sweep(grid)
    assert sweep.size == 100_000_000 * 2 * 3000 * 2
    with pytest.raises(InputError) as error:
        resolve(sweep, tmp_path / "runs")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 20e6  # bytes: the 1e8 values (0.8 GB as floats) were never listed
    message = str(error.value)
    assert "1,200,000,000,000 variants" in message and "--allow-large" in message
    assert (
        "policy.lambda_R (100,000,000) x policy.kind (2) x perturbations.0.force (3,000)" in message
    )
    assert "\n" not in message and str(grid) in message
    # values are computed when read, the last one exactly b
    assert sweep.axes[0].values[-1] == 1.0 and sweep.axes[0].values[1] == _round(0.01 + 0.99e-8)
    assert sweep.axes[2].values[1000] == [0.0, 1.0, 0.0] and sweep.axes[2].magnitudes[1000] == 1.0
    zipped = write_axes(
        tmp_path,
        [
            {"key": "policy.lambda_R", "linspace": [0.01, 1.0, 6]},
            {"key": "perturbations.0.force", "values": [1.0, 2.0], "along": [[1, 0, 0]] * 3},
        ],
        "zipped",
        mode="zip",
        repeats=3,
    )
    assert load_sweep(zipped).size == 6 * 3
    assert check_size(load_sweep(zipped)) == 18


def test_more_than_the_bound_exits_2_with_the_count(tmp_path, capsys):
    path = write_axes(
        tmp_path,
        [{"key": key, "linspace": [0.01, 1.0, 1000]} for key in
         ("policy.lambda_R", "policy.length_scale", "policy.signal_variance")],
    )  # fmt: skip
    assert main([str(path), "--out", str(tmp_path / "out"), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "1,000,000,000 variants" in err and "--allow-large" in err
    assert main([str(path), "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()
    assert MAX_VARIANTS == 100_000
    at_bound = write_axes(
        tmp_path, [{"key": "policy.lambda_R", "linspace": [0.01, 1, 100_000]}], "at_bound"
    )
    assert check_size(load_sweep(at_bound)) == MAX_VARIANTS
    assert check_size(load_sweep(path), None) == 10**9


def test_spaced_values_are_those_of_numpy():
    """Each value computed alone equals the value from the whole of numpy.linspace or
    numpy.geomspace (rounded to 12 significant digits), integers where all are."""
    rng = random.Random(7)
    specs = [("linear", 2, 4, 3), ("linear", 0, 10, 4), ("linear", 5, 5, 1), ("log", 0.01, 1, 5)]
    for _ in range(300):
        kind = rng.choice(["linear", "log"])
        if kind == "linear" and rng.random() < 0.5:
            a, b = rng.randint(-1000, 1000), rng.randint(-1000, 1000)
        else:
            a, b = 10 ** rng.uniform(-8, 8), 10 ** rng.uniform(-8, 8)
        specs.append((kind, a, b, rng.randint(1, 300)))
    for kind, a, b, n in specs:
        if kind == "log":
            expected = [_round(v) for v in np.geomspace(a, b, n)]
        else:
            whole = np.linspace(a, b, n)
            integers = isinstance(a, int) and isinstance(b, int)
            if integers and np.all(whole == np.round(whole)):
                expected = [int(v) for v in whole]
            else:
                expected = [_round(v) for v in whole]
        values = Spaced(kind, a, b, n)
        assert list(values) == expected, (kind, a, b, n)
        assert [type(v) for v in values] == [type(v) for v in expected]
        assert values[-1] == expected[-1] and values[1:3] == tuple(expected[1:3])


def test_grid_combinations_are_itertools_product_without_storing_the_axes():
    """The grid's order is itertools.product's (the first axis slowest), produced lazily:
    product would first store every index of each axis (1e8 of them for a long linspace)."""
    import itertools
    import math
    import random

    from wam_mic.sweeps.spec import _digits

    rng = random.Random(0)
    for _ in range(200):
        sizes = [rng.randint(1, 4) for _ in range(rng.randint(0, 4))]
        lazy = [_digits(k, sizes) for k in range(math.prod(sizes))]
        assert lazy == list(itertools.product(*map(range, sizes))), sizes


def test_without_out_a_sweep_s_name_must_be_a_plain_file_name(tmp_path, monkeypatch, capsys):
    path = write_sweep(tmp_path, 'base = "base.toml"\n', name="..toml")  # its name: "."
    monkeypatch.chdir(tmp_path)
    for extra in ([], ["--dry-run"]):
        assert main([str(path), *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1, err
        assert f"{path}: the sweep's name (its file's name): '.' is not a file name" in err
    assert not (tmp_path / "runs").exists()
    assert main([str(path), "--out", str(tmp_path / "out"), "--dry-run"]) == 0  # named: fine


def test_a_bad_variant_is_numbered_as_the_dry_run_lists_it(tmp_path, capsys):
    path = write_sweep(
        tmp_path, 'base = "base.toml"\n[[axis]]\nkey = "policy.lambda_R"\nvalues = [0.1, 0.2, -1]\n'
    )
    assert main([str(path), "--dry-run", "--out", str(tmp_path / "out")]) == 2
    captured = capsys.readouterr()
    listed = [line.split()[0] for line in captured.out.splitlines()[1:]]
    assert listed == ["0", "1"]  # from 0, as the table's variant column
    assert "axis 1 (policy.lambda_R), variant 2 (policy.lambda_R=-1)" in captured.err
    repeated = write_sweep(
        tmp_path,
        'base = "base.toml"\nrepeats = 2\n[[axis]]\nkey = "policy.lambda_R"\nvalues = [0.1, -1]\n',
        name="repeated.toml",
    )
    with pytest.raises(InputError, match=r"variants 2-3 \(policy\.lambda_R=-1\)"):
        resolve(load_sweep(repeated), tmp_path / "out" / "runs")


def test_a_dry_run_takes_no_lock_and_a_sweep_refuses_a_locked_folder(tmp_path):
    path = write_sweep(tmp_path, 'base = "base.toml"\n')
    out = tmp_path / "out"
    sweep = load_sweep(path)
    with folder_lock(out):  # another run writing `out`
        assert main([str(path), "--out", str(out), "--dry-run"]) == 0
        with pytest.raises(InputError, match="is being written by another run"):
            execute(sweep, resolve(sweep, out / "runs"), out, workers=1, progress=False)
    assert not out.exists()


def test_identical_variants_run_once_and_the_report_says_so(tmp_path, capsys):
    path = write_sweep(
        tmp_path, 'base = "base.toml"\n[[axis]]\nkey = "name"\nvalues = ["a", "a"]\n'
    )
    assert main([str(path), "--out", str(tmp_path / "out"), "--workers", "1"]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    assert "2 variants (1 distinct: identical ones run once), 1 run, 0 done before; 2 ok" in line
