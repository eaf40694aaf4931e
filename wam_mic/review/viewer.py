"""Rerun viewers for recordings: native, served to a browser, or fed live; offline by default.

Every viewer process started here gets :func:`viewer_environment`: Rerun's usage analytics
are off for it (Rerun reads that switch only from its config file,
``$XDG_CONFIG_HOME/rerun/analytics.json``, or skips analytics when ``CI`` is set; the
environment points ``XDG_CONFIG_HOME`` at a private folder whose config says "disabled", so
the user's own Rerun config is neither read nor changed). Writing a recording
(:func:`wam_mic.review.write_recording`) starts no viewer and opens no socket.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from wam_mic.errors import InputError
from wam_mic.review.entities import DEFAULT_RATE
from wam_mic.sim.gl import has_display
from wam_mic.storage import write_text

if TYPE_CHECKING:
    from wam_mic.experiments.runner import RunResult
    from wam_mic.review.video import Video

LOOPBACK = "127.0.0.1"


def rerun_executable() -> Path:
    """The ``rerun`` binary shipped by rerun-sdk (its ``rerun_cli`` package), else on ``PATH``.

    The packaged binary is preferred over ``PATH``, where a wrapper script (pyenv's shim,
    ``rerun_cli``'s launcher) may stand in front of it.

    Raises:
        FileNotFoundError: neither exists.
    """
    try:
        import rerun_cli

        packaged = Path(rerun_cli.__file__).parent / ("rerun.exe" if os.name == "nt" else "rerun")
        if packaged.is_file():
            return packaged
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("no rerun binary: install rerun-sdk (it ships one)")
    return Path(found)


def _offline_config_home() -> Path:
    """A private ``XDG_CONFIG_HOME`` (``~/.cache/wam_mic/rerun-config``) whose
    ``rerun/analytics.json`` disables analytics.

    Raises:
        StorageError: the config file could not be written (the message names it).
    """
    # In the user's cache rather than a shared temporary folder, which anyone may pre-empt.
    cache = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    home = Path(cache) / "wam_mic" / "rerun-config"
    config = home / "rerun" / "analytics.json"
    content = {
        "analytics_enabled": False,
        "analytics_id": "wam_mic-offline",
        "metadata": {},
        "config_file_path": str(config),
        "data_dir_path": str(home / "analytics"),
    }
    text = json.dumps(content)
    if not config.is_file() or config.read_text(encoding="utf-8") != text:
        write_text(config, text)  # whole or not at all: a concurrent viewer reads either
    return home


def viewer_environment(*, analytics: bool = False) -> dict[str, str]:
    """The environment for a Rerun process: this one's, with analytics off unless asked.

    Args:
        analytics: keep Rerun's own choice (the user's config) instead of disabling them.
    """
    env = dict(os.environ)
    if not analytics:
        env["XDG_CONFIG_HOME"] = str(_offline_config_home())
    return env


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port free on ``host`` now (the OS's choice; another process may take it later)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        return int(probe.getsockname()[1])


@dataclass
class Viewer:
    """A Rerun process started by this module; a context manager that stops it on exit."""

    process: subprocess.Popen
    grpc_url: str
    """Where an SDK sends data: ``rerun+http://HOST:PORT/proxy``."""
    web_url: str | None = None
    """The browser address of a served web viewer (``None`` for a native viewer)."""
    _log: Path | None = field(default=None, repr=False)

    def stderr(self) -> str:
        """What the process has written to its standard error so far."""
        if self._log is None or not self._log.is_file():
            return ""
        return self._log.read_text(encoding="utf-8", errors="replace")

    def close(self, timeout: float = 10.0) -> None:
        """Stop the process (terminate, then kill after ``timeout`` [s])."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=timeout)
        if self._log is not None:
            self._log.unlink(missing_ok=True)

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


PR_SET_PDEATHSIG = 1
"""Linux's ``prctl`` option: the signal a process receives when the thread that started it
ends (its parent's death included)."""


def _tied_to_this_thread() -> Callable[[], None] | None:
    """A ``preexec_fn`` after which the child gets SIGTERM when this thread ends, its process
    killed included (``kill -9``): no viewer orphaned. ``None`` where there is no such
    ``prctl`` (not Linux)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def tie() -> None:  # runs in the child, between fork and exec
        prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != parent:  # the parent died before prctl: nothing would signal
            os._exit(1)

    return tie


def _start(
    arguments: list[str], *, detach: bool, tied: bool = False
) -> tuple[subprocess.Popen, Path]:
    """Start ``rerun ARGUMENTS`` with its standard error in a temporary log file.

    Args:
        detach: in a session of its own (it outlives this process and its terminal).
        tied: stopped (SIGTERM) when the calling thread ends, on Linux
            (:func:`_tied_to_this_thread`); for viewers whose lifetime is one call.
    """
    fd, name = tempfile.mkstemp(prefix="wam_mic-rerun-", suffix=".log")
    log = Path(name)
    try:
        with os.fdopen(fd, "wb") as stderr:
            process = subprocess.Popen(
                [str(rerun_executable()), *arguments],
                env=viewer_environment(),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=stderr,
                start_new_session=detach,
                preexec_fn=_tied_to_this_thread() if tied and not detach else None,
            )
    except BaseException:
        log.unlink(missing_ok=True)
        raise
    return process, log


def _wait_until(ready, viewer: Viewer, timeout: float, what: str) -> None:
    """Return once ``ready()``; else stop ``viewer`` and raise. A signal's exception while
    waiting (Ctrl-C, the CLI's SIGTERM) stops it too: nothing is left running."""
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if viewer.process.poll() is not None:
                tail = viewer.stderr()[-2000:]
                code = viewer.process.returncode
                raise RuntimeError(f"rerun exited ({code}) before {what}: {tail}")
            if ready():
                return
            time.sleep(0.05)
        raise TimeoutError(f"rerun: no {what} within {timeout} s")
    except BaseException:
        viewer.close()
        raise


def _accepts(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.5):
            return True
    except OSError:
        return False


def _answers(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=1.0) as response:
            return response.status == 200
    except (urllib.error.URLError, OSError):
        return False


RRD_MAGIC = b"RRF"
"""How a Rerun ``.rrd`` file starts (``RRF`` and its format's version digit, ``RRF2`` today)."""


def check_recording(path: str | os.PathLike) -> None:
    """Raise :class:`InputError` naming ``path`` unless it is a file that starts as a Rerun
    recording does (:data:`RRD_MAGIC`): missing, a folder, empty or another kind of file is
    said before any viewer starts. Reads 4 bytes."""
    file = Path(path)
    if file.is_dir():
        raise InputError(f"{path}: is a folder, not a recording (an .rrd file)")
    if not file.is_file():
        raise InputError(f"{path}: no such recording")
    try:
        with open(file, "rb") as stream:
            head = stream.read(4)
    except OSError as exc:
        raise InputError(f"{path}: not readable ({exc.strerror})") from None
    if not head.startswith(RRD_MAGIC):
        what = "empty" if not head else "not a Rerun recording"
        raise InputError(f"{path}: {what} (a Rerun .rrd starts with {RRD_MAGIC.decode()})")


def serve(
    path: str | os.PathLike | None = None,
    *,
    bind: str = LOOPBACK,
    grpc_port: int | None = None,
    web_port: int | None = None,
    timeout: float = 30.0,
    detach: bool = False,
    tied: bool = False,
) -> Viewer:
    """Serve a recording (or, with ``path=None``, whatever an SDK sends) to web browsers.

    Runs ``rerun [PATH] --serve-web --bind BIND --port G --web-viewer-port W`` and returns
    once both its gRPC and HTTP servers answer. Open :attr:`Viewer.web_url` in a browser.

    Args:
        path: an ``.rrd`` file.
        bind: address to listen on; the loopback interface by default (nothing leaves the
            machine).
        grpc_port: port of the data (gRPC) server (a free one if ``None``).
        web_port: port of the page (HTTP) server (a free one if ``None``).
        timeout: how long to wait for the servers [s].
        detach: start the server in its own session, so it outlives this process.
        tied: stop the server when the calling thread ends (Linux), even by ``kill -9``;
            for a server whose lifetime is one call, such as :func:`view`'s.

    Raises:
        InputError: ``path`` is not a recording (:func:`check_recording`).
        RuntimeError, TimeoutError: the server exited or did not answer in time.
    """
    arguments = []
    if path is not None:
        check_recording(path)
        arguments.append(str(path))
    host = LOOPBACK if bind in ("0.0.0.0", "::") else bind
    grpc_port = grpc_port or free_port(host)
    web_port = web_port or free_port(host)
    arguments += ["--serve-web", "--bind", bind, "--port", str(grpc_port)]
    arguments += ["--web-viewer-port", str(web_port)]
    process, log = _start(arguments, detach=detach, tied=tied)
    grpc_url = f"rerun+http://{host}:{grpc_port}/proxy"
    viewer = Viewer(
        process,
        grpc_url,
        f"http://{host}:{web_port}/?url={urllib.parse.quote(grpc_url, safe='')}",
        log,
    )
    _wait_until(
        lambda: _accepts(host, grpc_port) and _answers(f"http://{host}:{web_port}/"),
        viewer,
        timeout,
        "web viewer",
    )
    return viewer


def spawn_viewer(
    *,
    port: int | None = None,
    web: bool | None = None,
    memory_limit: str = "75%",
    timeout: float = 30.0,
    detach: bool = True,
) -> Viewer:
    """Start a viewer that listens for an SDK's data (:func:`stream` feeds it).

    Args:
        port: the gRPC port to listen on (a free one if ``None``).
        web: serve a web viewer on the loopback interface instead of opening a native window;
            by default, when there is no display (:func:`has_display`).
        memory_limit: the native viewer's memory cap, as Rerun's ``--memory-limit``.
        timeout: how long to wait for it to listen [s].
        detach: start it in its own session, so it stays open when this process exits.

    Raises:
        RuntimeError, TimeoutError: the viewer exited or did not listen in time.
    """
    if web is None:
        web = not has_display()
    if web:
        return serve(grpc_port=port, timeout=timeout, detach=detach)
    port = port or free_port()
    arguments = ["--port", str(port), "--memory-limit", memory_limit, "--expect-data-soon"]
    process, log = _start(arguments, detach=detach)
    viewer = Viewer(process, f"rerun+http://{LOOPBACK}:{port}/proxy", None, log)
    _wait_until(lambda: _accepts(LOOPBACK, port), viewer, timeout, "viewer listening")
    return viewer


def stream(
    result: RunResult,
    *,
    rate: float = DEFAULT_RATE,
    viewer: Viewer | None = None,
    url: str | None = None,
    video: Video | None = None,
) -> Viewer | None:
    """Send a run's recording to a viewer (spawned by :func:`spawn_viewer` if none is given).

    The data and layout are those of :func:`~wam_mic.review.write_recording`.

    Args:
        result: the run (a :class:`~wam_mic.experiments.runner.RunResult`).
        rate: samples per simulated second [Hz].
        viewer: a viewer from :func:`spawn_viewer` or :func:`serve`.
        url: a gRPC address to send to instead (``rerun+http://HOST:PORT/proxy``).
        video: a :class:`~wam_mic.review.video.Video` of the run.

    Returns:
        The viewer sent to (``None`` when ``url`` was given).
    """
    # Imported here: showing a file (view, serve) needs neither the run's types nor Rerun's SDK.
    from wam_mic.review.blueprints import blueprint
    from wam_mic.review.recording import log_run, log_video, new_recording, run_scene

    if url is None:
        viewer = viewer or spawn_viewer()
        url = viewer.grpc_url
    scene = run_scene(result)
    recording = new_recording()
    recording.connect_grpc(
        url, default_blueprint=blueprint(result, video=video is not None, scene=scene)
    )
    log_run(result, recording, rate=rate, scene=scene)
    if video is not None:
        log_video(recording, video)
    recording.flush(timeout_sec=60.0)
    recording.disconnect()
    return viewer


def view(path: str | os.PathLike, *, web: bool | None = None, wait: bool = True) -> int | Viewer:
    """Open a recording in the Rerun viewer (``wam-mic view PATH``).

    Args:
        path: an ``.rrd`` file.
        web: serve it to a browser on the loopback interface instead of opening a native
            window; by default, when there is no display. The address is printed on stderr.
        wait: block until the viewer exits. Whatever ends the wait (the viewer's exit,
            Ctrl-C's ``KeyboardInterrupt``, the CLI's SIGTERM exception) stops the viewer,
            which is also tied to the calling thread (Linux: it gets SIGTERM if this
            process dies, even by ``kill -9``).

    Returns:
        With ``wait``, the viewer's exit code; otherwise the running :class:`Viewer`.

    Raises:
        InputError: ``path`` is not a recording (:func:`check_recording`).
        KeyboardInterrupt: with ``wait``, Ctrl-C (the viewer stopped first).
    """
    check_recording(path)
    if web is None:
        web = not has_display()
    if web:
        viewer = serve(path, tied=wait)
    else:
        process, log = _start([str(path)], detach=False, tied=wait)
        # A native viewer also listens for SDKs, on Rerun's default port.
        viewer = Viewer(process, f"rerun+http://{LOOPBACK}:9876/proxy", None, log)
    stop = wait
    try:
        if viewer.web_url is not None:
            print(f"Rerun web viewer: {viewer.web_url}", file=sys.stderr)
        if not wait:
            return viewer
        return viewer.process.wait()
    except BaseException:
        stop = True
        raise
    finally:
        if stop:
            viewer.close()
