"""Sweeps and real processes: a pool worker killed with SIGKILL, a sweep stopped with
SIGTERM, a dry run of an enormous sweep, a Ray address where nothing listens or nothing
answers (and the probe that tells), two sweeps on one folder, and a TMPDIR too long for the
worker server."""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_sweeps import write_sweep

from wam_mic.storage import folder_lock
from wam_mic.sweeps import read_table

SIX = """
base = "base.toml"
[[axis]]
key = "policy.lambda_R"
values = [0.05, 0.1, 0.2, 0.3, 0.4, 0.5]
"""
"""Six unit-mass variants."""

FAULTS = '''
"""Task functions for the sweep's workers that SIGKILL their own process."""
import os
import signal
from pathlib import Path

from wam_mic.sweeps import worker

MARKS = Path({marks!r})


def _victim(task) -> bool:
    with open(MARKS / "calls", "a") as calls:  # one short append: whole lines
        calls.write(f"{{task.hash}} {{os.getpid()}}\\n")
    return task.hash == (MARKS / "victim").read_text()


def kill_once(task, bundle):
    """The victim's worker dies the first time it takes the victim, once it has copied the
    victim's demonstrations into its temporary folder (whose path goes to MARKS/copy)."""
    if _victim(task) and not (MARKS / "killed").exists():
        (MARKS / "killed").touch()
        materialise = worker._materialise

        def materialise_then_die(bundle, digest, folder):
            copy = materialise(bundle, digest, folder)
            (MARKS / "copy").write_text(str(copy))
            os.kill(os.getpid(), signal.SIGKILL)

        worker._materialise = materialise_then_die
    return worker.run_task(task, bundle)


def kill_always(task, bundle):
    """The victim's worker dies every time it takes the victim."""
    if _victim(task):
        os.kill(os.getpid(), signal.SIGKILL)
    return worker.run_task(task, bundle)
'''

DRIVER = """
import json
import sys
from pathlib import Path

if __name__ == "__main__":  # the forkserver imports this file too
    sys.path.insert(0, {folder!r})  # before the first pool: the forkserver's sys.path
    import faults

    from wam_mic.sweeps import execute, load_sweep, resolve

    sweep = load_sweep({sweep!r})
    out = Path({out!r})
    variants = resolve(sweep, out / "runs")
    (faults.MARKS / "victim").write_text(variants[2].hash)
    said = []
    report = execute(
        sweep, variants, out, workers=2, progress=False, figures=False,
        task_function=getattr(faults, sys.argv[1]), say=said.append,
    )
    print(json.dumps({{"ran": report.ran, "statuses": report.statuses,
                       "victim": variants[2].hash, "said": said}}))
"""


def sweep_command(*args: str) -> list[str]:
    """``python -m wam_mic.cli sweep ARGS``."""
    return [sys.executable, "-m", "wam_mic.cli", "sweep", *args]


@contextlib.contextmanager
def short_temporary() -> Iterator[Path]:
    """A fresh folder with a short path, for TMPDIR: the forkserver's socket goes there, and
    pytest's own temporary paths (under xdist) are too long for an AF_UNIX address."""
    folder = Path(tempfile.mkdtemp(prefix="wm", dir="/tmp"))
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def run_with_faults(
    tmp_path: Path, function: str, temporary: Path | None = None
) -> tuple[dict, list[str], list[dict]]:
    """Run the six variants on two workers in a fresh process, the workers calling
    ``faults.FUNCTION`` (``TMPDIR``: ``temporary``); return its report, the calls
    (``hash pid``) and the table."""
    sweep = write_sweep(tmp_path, SIX)
    marks = tmp_path / "marks"
    marks.mkdir()
    (tmp_path / "faults.py").write_text(FAULTS.format(marks=str(marks)))
    out = tmp_path / "out"
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER.format(folder=str(tmp_path), sweep=str(sweep), out=str(out)))
    env = {**os.environ, "TMPDIR": str(temporary)} if temporary is not None else None
    done = subprocess.run(
        [sys.executable, str(driver), function],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.splitlines()[-1])
    calls = (marks / "calls").read_text().splitlines()
    return report, calls, read_table(out / "results.parquet")


def test_a_killed_worker_costs_only_its_variant_one_retry(tmp_path):
    with short_temporary() as temporary:
        report, calls, rows = run_with_faults(tmp_path, "kill_once", temporary)
        copy = Path((tmp_path / "marks" / "copy").read_text())
        assert temporary in copy.parents  # the killed worker had copied a demonstration
        assert not copy.exists()
        assert list(temporary.glob("wam_mic_sweep_*")) == []  # the driver removed its folder
    assert (tmp_path / "marks" / "killed").exists()  # a worker was killed, mid-variant
    assert report["statuses"] == {"ok": 6} and report["ran"] == 6
    assert [row["status"] for row in rows] == ["ok"] * 6
    hashes = [call.split()[0] for call in calls]
    victim = report["victim"]
    assert hashes.count(victim) == 2  # killed, then run again in the same sweep
    assert all(hashes.count(row["hash"]) == 1 for row in rows if row["hash"] != victim)
    pids = {call.split()[1] for call in calls if call.startswith(victim)}
    assert len(pids) == 2  # the second attempt ran in a new worker
    assert report["said"] == [
        f"  variant 2 ({victim}): its worker died (killed by SIGKILL); running it again"
    ]


def test_a_variant_that_always_kills_its_worker_is_an_error_after_two_attempts(tmp_path):
    report, calls, rows = run_with_faults(tmp_path, "kill_always")
    victim = report["victim"]
    assert report["statuses"] == {"ok": 5, "error": 1}
    hashes = [call.split()[0] for call in calls]
    assert hashes.count(victim) == 2
    assert all(hashes.count(row["hash"]) == 1 for row in rows if row["hash"] != victim)
    (error,) = [row for row in rows if row["status"] == "error"]
    assert error["hash"] == victim and error["variant"] == 2
    assert "a worker process died while running this variant, 2 times" in error["error"]
    assert "SIGKILL" in error["error"]


def test_sigterm_keeps_what_is_done_says_so_and_exits_143(tmp_path):
    path = write_sweep(
        tmp_path,
        'base = "base.toml"\n[[axis]]\nkey = "policy.lambda_R"\nlinspace = [0.05, 0.5, 40]\n',
    )
    out = tmp_path / "out"
    with short_temporary() as temporary:  # where the workers copy their demonstrations
        process = subprocess.Popen(
            sweep_command(str(path), "--out", str(out), "--workers", "1"),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "TMPDIR": str(temporary)},
        )
        deadline = time.monotonic() + 120
        while len(list(out.glob("runs/*/summary.json"))) < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        process.send_signal(signal.SIGTERM)
        stdout, stderr = process.communicate(timeout=120)
        left = list(temporary.iterdir())
    assert process.returncode == 143, stdout + stderr
    done = list(out.glob("runs/*/summary.json"))
    assert 2 <= len(done) < 40
    assert stderr.count("\n") == 1, stderr
    found = re.fullmatch(
        r"wam-mic: terminated: (\d+) of 40 variants finished, kept in (.+)/runs and "
        r"tabulated in (.+)/results\.csv; run the sweep again to resume\n",
        stderr,
    )
    assert found and int(found[1]) == len(done) and Path(found[2]) == out, stderr
    assert "nothing written" not in stderr
    assert len(read_table(out / "results.parquet")) == len(done)
    assert not (out / "figures").exists()
    assert left == []  # the stopped worker removed its copies, the driver its folder


def test_a_dry_run_of_an_enormous_sweep_says_its_size_first(tmp_path):
    path = write_sweep(
        tmp_path,
        'base = "base.toml"\n[[axis]]\nkey = "policy.lambda_R"\n'
        "linspace = [0.01, 1.0, 100000000]\n",
    )
    process = subprocess.Popen(
        sweep_command(str(path), "--dry-run", "--allow-large", "--out", str(tmp_path / "out")),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert process.stdout is not None
        first = process.stdout.readline()
        second = process.stdout.readline()
    finally:
        process.kill()
        process.communicate()
    assert first.startswith("sweep: 100,000,000 variants (grid of policy.lambda_R"), first
    assert "policy.lambda_R=0.01, seed=0" in second  # then each, as it is resolved
    assert not (tmp_path / "out").exists()


def test_a_ray_address_where_nothing_listens_exits_2_with_one_line(tmp_path):
    path = write_sweep(tmp_path, 'base = "base.toml"\n')
    with socket.socket() as probe:  # a port that was free: nothing listens there now
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    address = f"127.0.0.1:{port}"
    done = subprocess.run(
        sweep_command(
            str(path), "--out", str(tmp_path / "out"), "--backend=ray", "--address", address
        ),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1
    assert done.stderr.startswith(f"wam-mic: error: --address 127.0.0.1:{port}: ")
    assert not (tmp_path / "out").exists()
    malformed = subprocess.run(
        sweep_command(str(path), "--backend", "ray", "--address", "head-node"),
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert malformed.returncode == 2 and malformed.stderr.count("\n") == 1
    assert malformed.stderr.startswith("wam-mic: error: --address: expected HOST:PORT")
    assert list(tmp_path.glob("runs")) == []


def test_a_sweep_on_a_folder_another_run_is_writing_exits_2_and_writes_nothing(tmp_path):
    path = write_sweep(tmp_path, 'base = "base.toml"\n')
    out = tmp_path / "out"
    with folder_lock(out):  # what a running `wam-mic run` or sweep on `out` holds
        done = subprocess.run(
            sweep_command(str(path), "--out", str(out), "--workers", "1"),
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert done.returncode == 2, done.stderr
    assert done.stderr == f"wam-mic: error: --out: {out} is being written by another run\n"
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["base.toml", "sweep.toml"]


class Listener:
    """A loopback TCP port that accepts connections and never says anything (by default), or
    answers each with ``greeting`` (then stays silent), or closes each at once
    (``close_at_once``)."""

    def __init__(self, greeting: bytes = b"", close_at_once: bool = False) -> None:
        self.greeting, self.close_at_once = greeting, close_at_once
        self.server = socket.socket()
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(16)
        self.port = self.server.getsockname()[1]
        self.held: list[socket.socket] = []
        self.thread = threading.Thread(target=self._accept, daemon=True)
        self.thread.start()

    def _accept(self) -> None:
        while True:
            try:
                connection, _ = self.server.accept()
            except OSError:  # closed
                return
            if self.close_at_once:
                connection.close()
                continue
            if self.greeting:
                connection.sendall(self.greeting)
            self.held.append(connection)

    def close(self) -> None:
        self.server.close()
        for connection in self.held:
            connection.close()


def test_a_ray_address_that_answers_nothing_exits_2_with_one_line(tmp_path):
    """The probe (the HTTP/2 preface) finds the port silent: exit 2 before Ray is imported,
    within the 1 s ``WAM_MIC_RAY_CONNECT_TIMEOUT`` caps it to."""
    path = write_sweep(tmp_path, 'base = "base.toml"\n')
    listener = Listener()
    address = f"127.0.0.1:{listener.port}"
    try:
        done = subprocess.run(
            sweep_command(
                str(path), "--out", str(tmp_path / "out"), "--backend=ray", "--address", address
            ),
            capture_output=True,
            text=True,
            timeout=180,
            env={
                **os.environ,
                "WAM_MIC_RAY_CONNECT_TIMEOUT": "1",
            },  # the wait is the test's idle time
        )
    finally:
        listener.close()
    assert listener.held  # the probe connected
    assert done.returncode == 2, done.stderr
    assert done.stderr == (
        f"wam-mic: error: --address {address}: no Ray cluster answered within 1 s (the port "
        "accepts connections but sends no gRPC greeting); is it the head node's GCS port?\n"
    )
    assert not (tmp_path / "out").exists()  # Ray connects before the folder is claimed


HTTP2_SETTINGS = bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
"""An empty HTTP/2 SETTINGS frame: a gRPC server's first words (RFC 9113, 3.4)."""


@pytest.mark.parametrize(
    ("listener", "timeout", "says"),
    [
        (dict(), 0.3, "no Ray cluster answered within 0.3 s (the port accepts connections but"),
        (dict(close_at_once=True), 30.0, "no Ray cluster there ("),  # closed, or reset
        (dict(greeting=b"HTTP/1.1 400 Bad Request\r\n\r\n"), 30.0, "answers, but not in HTTP/2"),
        (dict(greeting=HTTP2_SETTINGS[:5]), 0.3, "no Ray cluster answered within 0.3 s"),
    ],
    ids=["silent", "closes", "http1", "half a frame"],
)
def test_the_address_probe_refuses_a_port_that_is_no_grpc_server(listener, timeout, says):
    """A port that answers at once (closes, or speaks HTTP/1) is refused for what it said,
    whatever the wait allowed (a long one: the listener's thread may be slow to accept on
    a loaded machine); a silent one, or half a frame, after the wait."""
    from wam_mic.errors import InputError
    from wam_mic.sweeps.executor import check_address

    server = Listener(**listener)
    address = f"127.0.0.1:{server.port}"
    try:
        start = time.monotonic()
        with pytest.raises(InputError) as error:
            check_address(address, timeout_s=timeout)
        waited = time.monotonic() - start
    finally:
        server.close()
    assert str(error.value).startswith(f"--address {address}: "), error.value
    assert says in str(error.value), error.value
    assert "\n" not in str(error.value)
    assert waited < timeout + 10  # bounded by the wait, not Ray's minutes of retries


def test_the_address_probe_accepts_a_server_that_greets_in_http2():
    from wam_mic.sweeps.executor import check_address

    server = Listener(greeting=HTTP2_SETTINGS)
    try:
        check_address(f"127.0.0.1:{server.port}", timeout_s=30)  # returns once greeted
        check_address(f"ray://127.0.0.1:{server.port}", timeout_s=30)
    finally:
        server.close()


def test_under_rays_tls_the_address_probe_checks_the_connection_only(monkeypatch):
    """TLS wraps Ray's gRPC: a TLS port answers no plain HTTP/2 preface, so only the TCP
    connection is checked (nothing listening is still refused)."""
    from wam_mic.errors import InputError
    from wam_mic.sweeps.executor import check_address

    monkeypatch.setenv("RAY_USE_TLS", "1")
    server = Listener()
    try:
        check_address(f"127.0.0.1:{server.port}", timeout_s=0.3)
    finally:
        server.close()
    with socket.socket() as probe:  # a port that was free: nothing listens there now
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(InputError, match="no Ray cluster there"):
        check_address(f"127.0.0.1:{port}", timeout_s=0.3)


def test_the_connect_watchdog_ends_a_hung_connect_with_exit_2_and_one_line():
    """Where the probe passed but ``ray.init`` never returns, the watchdog thread ends the
    process after ``WAM_MIC_RAY_CONNECT_TIMEOUT``."""
    code = (
        "import time\n"
        "from wam_mic.sweeps.executor import _connect_watchdog\n"
        "with _connect_watchdog('head:6379'):\n"
        "    time.sleep(60)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "WAM_MIC_RAY_CONNECT_TIMEOUT": "0.5"},
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr == (
        "wam-mic: error: --address head:6379: no Ray cluster answered within 0.5 s\n"
    )


@pytest.mark.skipif(
    "forkserver" not in multiprocessing.get_all_start_methods(), reason="no forkserver here"
)
def test_a_tmpdir_too_long_for_the_worker_server_is_one_line_naming_it(tmp_path):
    path = write_sweep(tmp_path, 'base = "base.toml"\n')
    with short_temporary() as temporary:
        deep = temporary / ("d" * 100)
        deep.mkdir()
        done = subprocess.run(
            sweep_command(str(path), "--out", str(tmp_path / "out"), "--workers", "1"),
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, "TMPDIR": str(deep)},
        )
        left = list(deep.glob("wam_mic_sweep_*"))
    assert done.returncode == 1, done.stderr
    assert done.stderr.count("\n") == 1, done.stderr
    assert done.stderr.startswith(f"wam-mic: error: TMPDIR={deep}: too long a path"), done.stderr
    assert "AF_UNIX path too long" in done.stderr
    assert left == []


def test_a_sweep_from_a_script_on_standard_input_is_refused_before_anything_starts(tmp_path):
    """``python - <<EOF``: the workers would each import ``<stdin>``, no file, and die with a
    traceback; the sweep says so in one line and writes nothing."""
    sweep = write_sweep(tmp_path, SIX)
    out = tmp_path / "out"
    script = (
        "from wam_mic.sweeps import execute, load_sweep, resolve\n"
        f"sweep = load_sweep({str(sweep)!r})\n"
        f"execute(sweep, resolve(sweep, {str(out)!r} + '/runs'), {str(out)!r}, workers=2)\n"
    )
    done = subprocess.run(
        [sys.executable, "-"], input=script, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 1
    assert "InputError: a local sweep's workers import the main script again" in done.stderr
    assert done.stderr.count("Traceback") == 1  # the script's own, no worker's
    assert not out.exists()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the point
def test_a_sigterm_swallowed_in_a_finaliser_still_stops_the_worker(monkeypatch):
    """The handler's SystemExit raised inside a ``__del__`` (a zip file's, in np.load) is
    ignored by Python; the worker then sent its outcome into a closed pipe, and its traceback
    reached the terminal beside the sweep's one line."""
    import multiprocessing
    from types import SimpleNamespace

    from wam_mic.sweeps import worker as pool_worker

    class Finaliser:
        def __del__(self):
            pool_worker._exit_on_sigterm(signal.SIGTERM, None)  # as if the signal came here

    def task_function(task, bundle):
        Finaliser()  # collected at once: its SystemExit is printed and ignored
        return pool_worker.Outcome(task.hash, "ok", 0.0, {}, None)

    monkeypatch.setattr(pool_worker, "_terminating", False)
    monkeypatch.setattr(pool_worker, "initialise", lambda: None)
    driver, end = multiprocessing.Pipe()
    driver.send((SimpleNamespace(hash="h"), {}))
    with pytest.raises(SystemExit) as stopped:
        pool_worker.serve(end, task_function)
    assert stopped.value.code == 143
    assert driver.recv() == os.getpid()  # the task was taken,
    assert not driver.poll(0.1)  # and no outcome sent
