"""Outputs never lie: bad input and occupied folders exit 2 before simulating, signals leave
nothing, a rerun replaces the folder whole."""

import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wam_mic.cli import main
from wam_mic.storage import MANIFEST


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wam_mic.cli", *args],
        capture_output=True,
        text=True,
        check=False,
        cwd=cwd,
    )


def _one_line_exit_2(process: subprocess.CompletedProcess, message: str) -> None:
    assert process.returncode == 2, process.stderr
    assert message in process.stderr
    assert "Traceback" not in process.stderr
    assert len(process.stderr.strip().splitlines()) == 1


class _InProcess:
    """``main`` in this process (no interpreter start-up), read like a finished process."""

    def __init__(self, capsys):
        self.capsys = capsys

    def __call__(self, *args: str) -> subprocess.CompletedProcess:
        code = main(list(args))
        captured = self.capsys.readouterr()
        return subprocess.CompletedProcess(args, code, captured.out, captured.err)


@pytest.fixture
def cli(capsys):
    return _InProcess(capsys)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[policy]\nlength_scale = nan\n", "policy.length_scale: must be a finite number"),
        ("[uncertainty]\ndistances = [0.1, inf]\n", "uncertainty.distances[1]: must be a finite"),
        (
            "duration = 1.0\n[[perturbations]]\nstart = 2.0\n",
            "perturbations[0].start: 2 s is after the run ends (1 s)",
        ),
        (
            "duration = 1.0\n[sensor]\ndropouts = [{ start = 5.0, duration = 0.2 }]\n",
            "sensor.dropouts[0].start: 5 s is after the run ends",
        ),
        (
            "duration = 1e9\n",
            "1,000,000,000,001 ticks (log about 7.2e+05 GB) pass the bound of 2,000,000",
        ),
        ("[plant]\ndt = 1e-9\n", "pass the bound of 2,000,000; --allow-long lifts it"),
    ],
)
def test_bad_values_exit_2_naming_file_and_key_with_nothing_written(tmp_path, text, message, cli):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    process = cli("run", str(path), "--out", str(out))
    _one_line_exit_2(process, message)
    assert str(path) in process.stderr
    assert not out.exists() and not list(tmp_path.glob(".out.partial*"))


def test_out_that_is_a_file_or_unwritable_fails_before_simulating(tmp_path, cli, monkeypatch):
    import wam_mic.experiments as experiments

    def no_simulation(*args, **kwargs):
        raise AssertionError("simulated before checking --out")

    monkeypatch.setattr(experiments, "run", no_simulation)
    occupied = tmp_path / "file"
    occupied.write_text("mine")
    process = cli("run", "transport", "--out", str(occupied))
    _one_line_exit_2(process, f"--out: {occupied} exists and is not a folder")
    assert occupied.read_text() == "mine"
    if os.geteuid() != 0:  # root writes anywhere: the permission check needs a user
        locked = tmp_path / "ro"
        locked.mkdir(mode=0o500)
        _one_line_exit_2(cli("run", "transport", "--out", str(locked / "x")), "cannot write")


def test_a_second_writer_to_the_same_out_is_refused(tmp_path):
    """In a subprocess: flock is per open file, so the refusal must come from another one."""
    out = tmp_path / "out"
    fd = os.open(tmp_path / ".out.lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)  # as a run in progress holds it
    try:
        process = _cli("run", "transport_unit_mass", "--out", str(out))
        _one_line_exit_2(process, f"--out: {out} is being written by another run")
    finally:
        os.close(fd)
    assert not out.exists()


def test_a_rerun_replaces_the_folder_whole(tmp_path, capsys):
    short = tmp_path / "short.toml"
    short.write_text("duration = 0.5\n")
    out = tmp_path / "out"
    assert main(["run", str(short), "--out", str(out)]) == 0
    assert (out / "recording.rrd").is_file()
    assert (out / "figures").is_dir()
    assert main(["run", str(short), "--out", str(out), "--no-recording", "--no-figures"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "scenario.toml", "summary.json"]
    assert json.loads((out / "summary.json").read_text())["scenario"] == "short"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "short.toml"]
    # A file the user added makes the folder no longer only wam_mic's: refused, kept.
    (out / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert main(["run", str(short), "--out", str(out)]) == 2
    assert "notes.txt" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in out.iterdir()) == [
        MANIFEST,
        "notes.txt",
        "scenario.toml",
        "summary.json",
    ]


@pytest.mark.parametrize(
    ("signum", "code", "word"),
    [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")],
)
def test_a_signal_prints_one_line_exits_128_plus_n_and_leaves_nothing(
    tmp_path, terminal_command, signum, code, word
):
    scenario = tmp_path / "long.toml"
    scenario.write_text("duration = 400.0\n")  # the unit mass, 400k ticks: several seconds
    out = tmp_path / "out"
    process = subprocess.Popen(
        terminal_command("wam_mic.cli", "run", str(scenario), "--out", str(out)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".out.partial-*")) and time.monotonic() < deadline:
        time.sleep(0.05)  # the output folder is claimed: the run has started
    time.sleep(1.5)
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == code, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"wam-mic: {word} at t = ")
    assert lines[0].endswith(" s of 400.00 s; nothing written")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.toml"]
