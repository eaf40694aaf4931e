"""The wam-mic command line: runs write their outputs; bad input exits 2 with one line."""

import json
import subprocess
import sys

import pytest

from wam_mic.cli import main
from wam_mic.storage import MANIFEST


def test_run_writes_a_summary(tmp_path, capsys):
    out = str(tmp_path / "out")
    assert main(["run", "transport_unit_mass", "--out", out, "--seed", "3"]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["scenario"] == "transport_unit_mass" and summary["seed"] == 3
    assert summary["parameters"]["policy"]["lambda_R"] == 0.1
    assert set(summary["tracking"]["rms_position_m"]) == {"x1", "x2", "x3", "norm"}
    assert summary["tracking"]["rms_position_m"]["norm"] <= 5e-3
    assert set(summary["gains"]["peak_time_s"]) == {"x1", "x2", "x3"}
    assert [p["name"] for p in summary["uncertainty"]["points"]["gp"]] == ["p1", "p2", "p3"]
    assert summary["real_time_factor"] > 0
    assert "tracking RMS position error" in capsys.readouterr().out
    assert (tmp_path / "out" / "recording.rrd").stat().st_size > 0
    figures = sorted(p.name for p in (tmp_path / "out" / "figures").glob("*.png"))
    assert figures == [
        "fig3_positions_velocities.png",
        "fig4_energy_stiffness_damping.png",
        "fig7_probe_gains.png",
    ]
    assert not [p for p in (tmp_path / "out").rglob("*") if "tmp" in p.name]


def test_no_recording_no_figures_writes_the_summary_and_scenario_only(tmp_path, capsys):
    out = tmp_path / "out"
    args = ["run", "transport_unit_mass", "--out", str(out), "--no-recording", "--no-figures"]
    assert main(args) == 0
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "scenario.toml", "summary.json"]
    assert capsys.readouterr().out.splitlines()[-1].endswith(": summary.json, scenario.toml")


def test_run_ends_by_saying_how_to_open_its_recording(tmp_path, capsys):
    out = tmp_path / "my run"
    assert main(["run", "transport_unit_mass", "--out", str(out), "--no-figures"]) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert last == f"  open it: wam-mic view '{out}/recording.rrd'"
    assert (out / "recording.rrd").is_file()
    assert main(["run", "transport_unit_mass", "--out", str(out), "--no-recording"]) == 0
    assert "open it" not in capsys.readouterr().out


def test_view_of_a_missing_recording_is_bad_input(tmp_path, capsys):
    assert main(["view", str(tmp_path / "nothing.rrd")]) == 2
    assert "no such recording" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("content", "says"),
    [
        (b"garbage\n", "not a Rerun recording (a Rerun .rrd starts with RRF)"),
        (b"", "empty (a Rerun .rrd starts with RRF)"),
        (None, "is a folder, not a recording"),
    ],
)
def test_view_of_what_is_not_a_recording_is_bad_input_before_any_viewer(
    tmp_path, capsys, monkeypatch, content, says
):
    from wam_mic.review import viewer

    monkeypatch.setattr(viewer, "_start", lambda *a, **k: pytest.fail("a viewer started"))
    path = tmp_path / "g.rrd"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    assert main(["view", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"wam-mic: error: {path}: {says}") and err.count("\n") == 1, err


def test_list_names_the_bundled_scenarios(capsys):
    assert main(["list"]) == 0
    listed = capsys.readouterr().out
    for name in ("transport", "perturbation", "uncertainty", "gmm_comparison"):
        assert name in listed


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no such scenario"),
        ("bogus = 1\n", "unknown key 'bogus'"),
        ("[demonstrations]\nfiles = ['missing.npz']\n", "missing.npz: no such demonstration"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_nothing_written(tmp_path, capsys, content, message):
    target = "no_such_scenario"
    if content is not None:
        target = str(tmp_path / "bad.toml")
        (tmp_path / "bad.toml").write_text(content)
    out = tmp_path / "out"
    assert main(["run", target, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and not list(tmp_path.glob(".out.partial*"))  # nothing written


def test_the_console_script_prints_no_traceback_on_bad_input(tmp_path):
    """The real process: exit code 2 and one line, no traceback."""
    process = subprocess.run(
        [sys.executable, "-m", "wam_mic.cli", "run", str(tmp_path / "none.toml")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert process.returncode == 2
    assert "no such scenario file" in process.stderr and "Traceback" not in process.stderr
    assert len(process.stderr.strip().splitlines()) == 1


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_the_console_script_returns_freed_arrays_to_the_system():
    """After a large array is freed, glibc heaps later arrays up to its size and keeps them
    resident when freed; with the console script's threshold they are returned."""
    code = "\n".join(
        [
            "import sys",
            "import numpy as np",
            "def rss():",
            "    with open('/proc/self/status') as f:",
            "        return next(int(l.split()[1]) for l in f if l.startswith('VmRSS')) / 1024",
            "if sys.argv[1] == 'fixed':",
            "    from wam_mic.cli import _return_freed_arrays",
            "    assert _return_freed_arrays()",
            "a = np.ones(4_000_000); del a",  # 32 MB, mapped, freed: glibc raises its threshold
            "before = rss()",
            "b = np.ones(2_000_000); del b",  # 16 MB: heaped (and kept) unless fixed
            "print(rss() - before)",
        ]
    )
    grown = {
        mode: float(
            subprocess.run(
                [sys.executable, "-c", code, mode], capture_output=True, text=True, check=True
            ).stdout
        )
        for mode in ("default", "fixed")
    }
    assert grown["default"] > 12.0, grown  # the premise: glibc's dynamic threshold kept it
    assert grown["fixed"] < 2.0, grown


def test_video_without_its_extra_is_refused_before_simulating(tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "imageio_ffmpeg" else real(name, *a),
    )

    def never(*args, **kwargs):
        raise AssertionError("simulated a run refused for its options")

    monkeypatch.setattr("wam_mic.experiments.run", never)
    assert main(["run", "transport", "--video", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["wam-mic: error: --video: needs the video extra (pip install 'wam_mic[video]')"]
    assert not (tmp_path / "out").exists()


def test_spawn_says_the_viewer_stays_and_how_to_stop_it(tmp_path, capsys, monkeypatch):
    import types

    import wam_mic.review as review

    viewer = types.SimpleNamespace(
        web_url="http://127.0.0.1:9090",
        grpc_url="rerun+http://127.0.0.1:1/proxy",
        process=types.SimpleNamespace(pid=4242),
    )
    monkeypatch.setattr(review, "spawn_viewer", lambda: viewer)
    sent = []
    monkeypatch.setattr(review, "stream", lambda result, **kw: sent.append(kw["viewer"]))
    args = ["run", "transport_unit_mass", "--spawn", "--no-recording", "--no-figures"]
    assert main([*args, "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert (
        "  Rerun viewer at http://127.0.0.1:9090: it stays open after this command; close its "
        "window or stop it with `kill 4242`" in out
    )
    assert sent == [viewer]
