"""A full disk, and signals, in real processes: every write fails with exit 1 and one line, the
previous run intact, nothing hanging; `view` stopped by a signal says so and leaves no viewer.

The "disk" fills through the child's file-size limit (``RLIMIT_FSIZE``, SIGXFSZ ignored):
past the limit, ``write()`` fails with EFBIG as it fails with ENOSPC on a full disk, without
root or a real file system to fill. Each limit is chosen from the sizes of the previous run's
files, half-way between the files written before the one under test (which fit) and that
one (which does not): a new run's files differ in size from the previous run's by a few
bytes at most (``summary.json`` holds wall times).
"""

from __future__ import annotations

import errno
import os
import queue
import re
import resource
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from wam_mic.errors import StorageError

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="RLIMIT_FSIZE and /proc, as on Linux"
)

PROCESS_TIMEOUT = 120.0
"""Longest wait for one wam-mic process [s]: generous for a slow CI machine (a run here
simulates 4 s of the unit-mass transport and writes its figures and recording)."""


def _tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder``, hidden ones included (relative path -> bytes)."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def _file_size_limit(limit: int):
    """A ``preexec_fn``: writes past ``limit`` bytes of a file fail with EFBIG."""

    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of being killed
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def _wam_mic(*args: str, limit: int | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wam_mic.cli", *args],
        capture_output=True,
        text=True,
        timeout=PROCESS_TIMEOUT,
        preexec_fn=None if limit is None else _file_size_limit(limit),
    )


SCENARIO = """\
# The unit-mass transport (the default scenario) cut to 4 s, without the GMM baseline: what a
# run writes (its summary, scenario, three figures and recording), at a fraction of the cost.
description = "tests/test_full_disk.py: the unit-mass transport, 4 s"
duration = 4.0

[uncertainty]
compare_baseline = false
"""
"""The scenario every process here runs. Its recording (4 s at 100 Hz) is larger than any
other file, and its figures larger than its summary, as the limits below need."""


@pytest.fixture(scope="module")
def scenario(tmp_path_factory) -> str:
    """:data:`SCENARIO`'s file."""
    path = tmp_path_factory.mktemp("scenario") / "transport_4s.toml"
    path.write_text(SCENARIO)
    return str(path)


@pytest.fixture(scope="module")
def previous(scenario, tmp_path_factory) -> Path:
    """A whole run, written without a limit (which also fills the caches that a limited
    process would otherwise write: numba's, matplotlib's)."""
    out = tmp_path_factory.mktemp("previous") / "run"
    done = _wam_mic("run", scenario, "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture
def out(previous, tmp_path) -> Path:
    """A copy of the previous run, as the ``--out`` of the run under test."""
    out = tmp_path / "run"
    shutil.copytree(previous, out)
    return out


def _assert_refused(done, out: Path, before: dict[str, bytes], name: str) -> None:
    """Exit 1, one line naming ``name`` (a path under the run folder), no traceback, the
    previous run as it was and no temporary file left beside it or in it."""
    assert done.returncode == 1, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert "Traceback" not in done.stderr
    assert lines[0].startswith("wam-mic: error: file too large")
    assert lines[0].endswith(f"/{name}"), lines[0]
    assert _tree(out) == before
    left = [p.name for p in out.parent.rglob("*") if ".tmp" in p.name or ".partial" in p.name]
    assert left == []


def _sizes(folder: Path) -> dict[str, int]:
    return {name: len(data) for name, data in _tree(folder).items()}


def test_a_full_disk_on_the_recording_is_exit_1_and_nothing_hangs(out, scenario):
    sizes = _sizes(out)
    others = max(size for name, size in sizes.items() if name != "recording.rrd")
    assert others < sizes["recording.rrd"]
    limit = (others + sizes["recording.rrd"]) // 2  # everything else fits; the recording not
    before = _tree(out)
    done = _wam_mic("run", scenario, "--out", str(out), limit=limit)
    _assert_refused(done, out, before, "recording.rrd")


def test_a_full_disk_on_summary_json_is_exit_1(out, scenario):
    sizes = _sizes(out)
    assert sizes["scenario.toml"] < sizes["summary.json"]
    limit = (sizes["scenario.toml"] + sizes["summary.json"]) // 2  # scenario.toml, first, fits
    before = _tree(out)
    done = _wam_mic("run", scenario, "--out", str(out), limit=limit)
    _assert_refused(done, out, before, "summary.json")


def test_a_full_disk_on_a_figure_is_exit_1(out, scenario):
    sizes = _sizes(out)
    figures = [name for name in sizes if name.startswith("figures/")]
    written_before = max(sizes["summary.json"], sizes["scenario.toml"])
    assert figures and written_before < min(sizes[name] for name in figures)
    limit = (written_before + min(sizes[name] for name in figures)) // 2  # no figure fits
    before = _tree(out)
    done = _wam_mic("run", scenario, "--out", str(out), limit=limit)
    named = re.search(r"/(figures/[^/]+\.png)$", done.stderr.strip())
    assert named is not None and named[1] in figures, done.stderr
    _assert_refused(done, out, before, named[1])


def test_no_space_while_recording_is_one_line_naming_the_file(short_run, tmp_path):
    """ENOSPC from the file (as a full disk gives it), in this process: the copy's failure
    stops the logging and surfaces as a StorageError; Rerun's writer is left with nothing
    to wait for."""
    from wam_mic.review import recording
    from wam_mic.review.blueprints import blueprint

    class Full:
        def write(self, data) -> int:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    result = short_run("transport_unit_mass")
    stream = recording.new_recording()
    path = tmp_path / "recording.rrd"
    with (
        pytest.raises(StorageError) as caught,
        recording._PipedFile(stream, Full(), path, blueprint(result)) as sink,
    ):
        recording.log_run(result, stream, checkpoint=sink.check)
        sink.flush()
    assert str(caught.value) == f"no space left on device writing {path}"


def _limited_python(code: str, limit: int) -> subprocess.CompletedProcess:
    """Run ``code`` in a child Python that sets its file-size limit to ``limit`` bytes where
    ``code`` calls ``limit_writes()`` (after what it computes unlimited, such as a
    simulation whose compiled kernels numba may cache), and prints a StorageError on stderr
    with exit 1 as the CLI does."""
    prelude = textwrap.dedent(
        f"""
        import resource, signal, sys
        from wam_mic.errors import StorageError

        def limit_writes():
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
        """
    )
    body = "try:\n" + textwrap.indent(textwrap.dedent(code), "    ")
    body += "\nexcept StorageError as exc:\n    print(exc, file=sys.stderr)\n    sys.exit(1)\n"
    return subprocess.run(
        [sys.executable, "-c", prelude + body],
        capture_output=True,
        text=True,
        timeout=PROCESS_TIMEOUT,
    )


def test_a_full_disk_on_a_demonstration_keeps_the_previous_file(tmp_path):
    path = tmp_path / "demo.npz"
    path.write_bytes(b"previous")
    done = _limited_python(
        f"""
        from wam_mic.demos.synthetic import bag_carrying_demonstration
        demo = bag_carrying_demonstration(seed=0)
        limit_writes()
        demo.save({str(path)!r})
        """,
        limit=1000,
    )
    assert done.returncode == 1, done.stderr
    assert done.stderr.strip().splitlines() == [
        f"file too large (a file-size limit?) writing {path}"
    ]
    assert path.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["demo.npz"]


def test_a_full_disk_on_the_video_is_an_error_not_a_truncated_mp4(tmp_path):
    """ffmpeg writes the MP4 itself; its failure (here killed by SIGXFSZ, which a child gets
    back by default) is an error naming the file, never a cut video put in place."""
    pytest.importorskip("imageio_ffmpeg")
    path = tmp_path / "side.mp4"
    path.write_bytes(b"previous")
    done = _limited_python(
        f"""
        import dataclasses
        from wam_mic.experiments import load_scenario, run
        from wam_mic.review.video import write_video
        scenario = load_scenario("transport")
        result = run(dataclasses.replace(scenario, duration=0.5))
        limit_writes()
        write_video(result, {str(path)!r}, fps=10.0, width=320, height=240)
        """,
        limit=1000,
    )
    assert done.returncode == 1, done.stderr
    assert done.stderr.strip().splitlines() == [
        f"file too large (a file-size limit?) writing {path}"
    ]
    assert path.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["side.mp4"]


# -- view ---------------------------------------------------------------------------------------


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid``."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # ended meanwhile
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _running(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie (ended, waiting to be reaped)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def _start_view(command: list[str]) -> tuple[subprocess.Popen, queue.Queue, list[int]]:
    """Start ``wam-mic view --web`` and wait until it serves; return it, the queue of its
    standard-error lines and the viewer processes it started."""
    process = subprocess.Popen(
        command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    lines: queue.Queue = queue.Queue()

    def read() -> None:
        assert process.stderr is not None
        for line in process.stderr:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=read, daemon=True).start()
    try:
        while True:
            line = lines.get(timeout=PROCESS_TIMEOUT)
            assert line is not None, "wam-mic view ended before serving"
            if line.startswith("Rerun web viewer: http://127.0.0.1:"):
                break
        viewers = _children(process.pid)
        assert viewers, "no viewer process"
    except BaseException:
        process.kill()
        process.wait()
        raise
    return process, lines, viewers


def _rest(lines: queue.Queue) -> list[str]:
    rest = []
    while (line := lines.get(timeout=PROCESS_TIMEOUT)) is not None:
        rest.append(line.rstrip("\n"))
    return rest


@pytest.mark.parametrize(
    ("name", "code", "how"),
    [("SIGTERM", 143, "terminated"), ("SIGINT", 130, "interrupted")],
)
def test_view_stopped_by_a_signal_says_so_and_stops_its_viewer(
    previous, terminal_command, name, code, how
):
    recording = previous / "recording.rrd"
    command = terminal_command("wam_mic.cli", "view", str(recording), "--web")
    process, lines, viewers = _start_view(command)
    process.send_signal(getattr(signal, name))
    assert process.wait(timeout=PROCESS_TIMEOUT) == code
    assert _rest(lines) == [f"wam-mic: stopped viewing {recording} ({how})"]
    assert not [pid for pid in viewers if _running(pid)]


def test_view_killed_leaves_no_viewer_running(previous, terminal_command):
    """SIGKILL gives wam-mic no chance to stop its viewer: the kernel does (the viewer is
    tied to it), so nothing is left serving."""
    command = terminal_command("wam_mic.cli", "view", str(previous / "recording.rrd"), "--web")
    process, _, viewers = _start_view(command)
    process.kill()
    process.wait(timeout=PROCESS_TIMEOUT)
    for _ in range(int(PROCESS_TIMEOUT / 0.1)):  # the viewer's own exit, once signalled
        if not any(_running(pid) for pid in viewers):
            break
        time.sleep(0.1)
    running = [pid for pid in viewers if _running(pid)]
    for pid in running:  # do not leave it behind if the test fails
        os.kill(pid, signal.SIGKILL)
    assert running == []
