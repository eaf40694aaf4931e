"""The ``wam-mic`` command line: run scenarios, list them."""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import shlex
import signal
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

from tqdm import tqdm

from wam_mic.errors import InputError, StorageError
from wam_mic.storage.files import reason

EXIT_OK, EXIT_ENVIRONMENT, EXIT_BAD_INPUT, EXIT_DEGRADED = 0, 1, 2, 3
EXIT_SIGINT, EXIT_SIGTERM = 130, 143  # 128 + the signal's number, as a shell reports it
ENVIRONMENT_ERRNOS = frozenset(
    {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EACCES, errno.EPERM, errno.EROFS, errno.EIO}
)
"""What an ``OSError`` from outside wam_mic's writers (a library's cache, say) must carry to be
reported as the machine's failure, exit 1 in one line, rather than as a bug."""


class Terminated(BaseException):
    """SIGTERM, raised in the main thread like SIGINT's KeyboardInterrupt (a BaseException,
    so that no ``except Exception`` swallows it)."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated


class _Clock:
    """Where the run is: its simulated duration once planned, and the fraction done."""

    def __init__(self) -> None:
        self.duration: float | None = None
        self.fraction = 0.0

    def __str__(self) -> str:
        if self.duration is None:
            return "before the simulation started"
        return f"at t = {self.fraction * self.duration:.2f} s of {self.duration:.2f} s"


_clock = _Clock()


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wam-mic",
        description="Uncertainty-aware minimal intervention control (Silvério et al., IROS 2018).",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = commands.add_parser("run", help="run a scenario headless and write its outputs")
    run.add_argument("scenario", metavar="SCENARIO_OR_PATH", help="bundled name or a TOML file")
    run.add_argument("--out", type=Path, help="output folder (default: runs/<scenario>)")
    run.add_argument("--seed", type=int, help="override the scenario's seed")
    run.add_argument(
        "--no-recording", action="store_true", help="skip recording.rrd (summary and figures only)"
    )
    run.add_argument(
        "--no-figures",
        action="store_true",
        help="skip figures/ (a batch of runs that only reads summary.json)",
    )
    run.add_argument("--spawn", action="store_true", help="also send the run to a Rerun viewer")
    run.add_argument(
        "--video",
        action="store_true",
        help="also render side.mp4 from the 'side' camera (WAM runs; needs wam_mic[video])",
    )
    run.add_argument(
        "--rate", type=float, default=100.0, help="recording samples per simulated second [Hz]"
    )
    run.add_argument(
        "--allow-long",
        action="store_true",
        help="lift the bound on ticks and log memory (see wam_mic.experiments.runner.MAX_TICKS)",
    )

    from wam_mic.sweeps.cli import add_parser as add_sweep_parser

    add_sweep_parser(commands)

    view = commands.add_parser("view", help="open a recording in the Rerun viewer")
    view.add_argument("path", type=Path, metavar="PATH", help="a recording.rrd")
    view.add_argument(
        "--web", action="store_true", help="serve it to a browser on loopback (default headless)"
    )

    listing = commands.add_parser(
        "list", help="list the scenarios ($WAM_MIC_SCENARIOS's, then the bundled ones)"
    )
    listing.add_argument("folder", nargs="?", type=Path, help="list this folder's instead")

    demos = commands.add_parser("demos", help="demonstrations")
    demo_commands = demos.add_subparsers(dest="demos_command", required=True, metavar="ACTION")
    record = demo_commands.add_parser(
        "record", help="record kinesthetic demonstrations of the bag transport in MuJoCo"
    )
    record.add_argument(
        "--out", type=Path, default=Path("demos"), metavar="DIR", help="folder (default: ./demos)"
    )
    record.add_argument(
        "--force", action="store_true", help="overwrite existing files (never a folder)"
    )
    record.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=[0, 1, 2, 3, 4],
        metavar="N",
        help="one demonstration each, 0 to 2**63 - 1 (default: 0 1 2 3 4)",
    )
    record.add_argument(
        "--prefix",
        default="transport_demo",
        metavar="P",
        help="file name prefix: DIR/P_SEED.npz (default: transport_demo)",
    )
    record.add_argument(
        "--robot",
        default="wam",
        metavar="NAME",
        help="the arm taught, by name (default: wam; see `robot list`)",
    )
    synthetic = demo_commands.add_parser(
        "synthetic",
        help="write a seeded synthetic demonstration (no physics) to an NPZ or CSV file",
    )
    synthetic.add_argument(
        "out", type=Path, metavar="OUT", help="file to write, its format by suffix: .npz or .csv"
    )
    synthetic.add_argument("--force", action="store_true", help="overwrite an existing OUT")
    synthetic.add_argument(
        "--seed", type=int, default=0, metavar="N", help="generator seed (default: 0)"
    )
    synthetic.add_argument(
        "--rate",
        type=float,
        default=100.0,
        metavar="HZ",
        help="sample rate [Hz], 0.125 to 249999.875 (2 to MAX_SAMPLES samples; default: 100)",
    )

    robot = commands.add_parser("robot", help="the arms wam_mic knows")
    robot_commands = robot.add_subparsers(dest="robot_command", required=True, metavar="ACTION")
    export = robot_commands.add_parser(
        "export", help="write an arm's MuJoCo model, with wam_mic's additions, as one MJCF"
    )
    export.add_argument("name", metavar="NAME", help="a registered arm: wam, panda, xarm7")
    export.add_argument("out", type=Path, metavar="OUT.xml", help="MJCF file to write")
    export.add_argument("--force", action="store_true", help="replace an existing OUT.xml")
    robot_commands.add_parser("list", help="the registered arms, their joints and model files")
    return parser


def _say(message: str) -> None:
    """A line about what wam-mic did beside the work asked (recovered or kept files)."""
    print(f"wam-mic: {message}", file=sys.stderr)


@contextlib.contextmanager
def _held_numerical_warnings() -> Iterator[list[warnings.WarningMessage]]:
    """Hold back the RuntimeWarnings (NumPy's overflow, invalid value) a run raises, into
    the list yielded; any other warning is shown as it would have been. A run whose
    numbers overflowed is degraded and says why (:func:`wam_mic.experiments.metrics.status`),
    so its warnings are summed up in one line after it (:func:`_say_numerical`), not a
    screen of them; a run that fails drops them with its one-line error."""
    with warnings.catch_warnings(record=True) as caught:
        yield caught
    for warning in caught:
        if not issubclass(warning.category, RuntimeWarning):
            warnings.showwarning(
                warning.message, warning.category, warning.filename, warning.lineno
            )


def _say_numerical(caught: list[warnings.WarningMessage]) -> None:
    held = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    if held:
        first = held[0]
        where = f"{Path(first.filename).name}:{first.lineno}"
        _say(
            f"{len(held)} numerical warning(s) during the run, the first: {first.message} ({where})"
        )


def _run(args) -> int:
    from wam_mic.experiments.scenario import load_scenario

    # The scenario and the options are checked before the simulation, the recording and the
    # figures are imported: bad input is one line within a fraction of a second.
    scenario = load_scenario(args.scenario)
    if args.seed is not None:
        from wam_mic._validate import seed as check_seed

        check_seed(args.seed, "--seed")
    tick_rate = 1.0 / scenario.plant.dt
    if not 0 < args.rate <= tick_rate:
        # A recording samples the run's ticks: above the tick rate there is nothing more.
        raise InputError(
            f"--rate: must be a positive number of samples per second, at most the plant's "
            f"tick rate 1 / plant.dt = {tick_rate:g} Hz, got {args.rate:g}"
        )
    if args.video and scenario.plant.kind != "arm":
        raise InputError("--video: only WAM runs have a scene to render")
    if args.video:
        import importlib.util

        if importlib.util.find_spec("imageio_ffmpeg") is None:
            raise InputError("--video: needs the video extra (pip install 'wam_mic[video]')")
    from wam_mic.experiments import run, write_outputs
    from wam_mic.experiments.runner import MAX_TICKS
    from wam_mic.review import stream, write_figures, write_recording, write_video
    from wam_mic.storage import OutputFolder

    out_dir = args.out or Path("runs") / scenario.name
    one_scene: contextlib.AbstractContextManager[None] = contextlib.nullcontext()
    if scenario.plant.kind == "arm":
        # One scene: MuJoCo's cached copy of its meshes would never be read.
        from wam_mic.sim.scene import asset_cache_off

        one_scene = asset_cache_off()
    with _held_numerical_warnings() as caught, one_scene, OutputFolder(out_dir, say=_say) as folder:
        viewer = live = None
        if args.spawn:
            from wam_mic.review import spawn_viewer
            from wam_mic.review.live import LiveStream

            viewer = spawn_viewer()
            where = f" at {viewer.web_url}" if viewer.web_url else ""
            # Detached on purpose: the run's data stays on view after wam-mic exits.
            print(
                f"  Rerun viewer{where}: it stays open after this command; "
                f"close its window or stop it with `kill {viewer.process.pid}`"
            )
            if scenario.plant.kind == "arm":  # the unit mass runs in batch: sent when done
                live = LiveStream(viewer.grpc_url, name=scenario.name)
        # tqdm's delay keeps runs shorter than a second free of a bar.
        with tqdm(
            total=100, desc=scenario.name, unit="%", delay=1.0, leave=False, disable=None
        ) as bar:

            def progress(fraction: float) -> None:
                _clock.fraction = fraction
                bar.update(round(100 * fraction) - bar.n)

            def planned(duration: float, ticks: int) -> None:
                _clock.duration = duration

            result = run(
                scenario,
                seed=args.seed,
                progress=progress,
                monitor=live,
                planned=planned,
                max_ticks=None if args.allow_long else MAX_TICKS,
                unperturbed=not args.no_figures,  # only the figures draw it
            )
        if live is not None:
            live.close()
        write_outputs(result, folder.path)
        figures = (
            [] if args.no_figures else write_figures(result, folder.path / "figures", say=_say)
        )
        video = write_video(result, folder.path / "side.mp4") if args.video else None
        if not args.no_recording:
            write_recording(result, folder.path / "recording.rrd", rate=args.rate, video=video)
        if viewer is not None:
            stream(result, rate=args.rate, viewer=viewer, video=video)
        folder.commit()
    _report(result, out_dir, figures, video is not None, not args.no_recording)
    _say_numerical(caught)
    status = result.summary.get("status", "ok")
    if status != "ok":
        reasons = "; ".join(result.summary.get("status_reasons", []))
        print(f"wam-mic: run {status}: {reasons}", file=sys.stderr)
        return EXIT_DEGRADED
    return EXIT_OK


def _report(result, out_dir: Path, figures, video: bool, recording: bool) -> None:
    s = result.summary
    print(
        f"{s['scenario']}: {s['ticks']} ticks, {s['simulated_time_s']:.2f} s simulated "
        f"in {s['wall_time_s']:.2f} s (real-time factor {s['real_time_factor']:.1f})"
    )
    if s["tracking"]:
        rms = s["tracking"]["rms_position_m"]
        print(
            f"  tracking RMS position error {1e3 * rms['norm']:.2f} mm "
            f"(x1 {1e3 * rms['x1']:.2f}, x2 {1e3 * rms['x2']:.2f}, x3 {1e3 * rms['x3']:.2f})"
        )
    peaks = s["gains"]
    print(
        "  peak stiffness "
        + ", ".join(
            f"{axis} {peaks['max_stiffness'][axis]:.1f} N/m at {peaks['peak_time_s'][axis]:.2f} s"
            for axis in ("x1", "x2", "x3")
        )
    )
    for i, pulse in enumerate(s["perturbations"]):
        dev = pulse["max_deviation_m"]
        recovery = pulse.get("recovery_s")
        back = "never back within 1 cm" if recovery is None else f"back in {recovery:.2f} s"
        response = pulse.get("response_deviation_m")
        first = (
            "; in its first second "
            + ", ".join(f"{axis} {1e3 * response[axis]:.1f}" for axis in ("x1", "x2", "x3"))
            if response
            else ""
        )
        print(
            f"  perturbation {i + 1} at {pulse['start_s']:.2f} s: max deviation "
            + ", ".join(f"{axis} {1e3 * dev[axis]:.1f} mm" for axis in ("x1", "x2", "x3"))
            + first
            + (f"; {back}" if "recovery_s" in pulse else "")
        )
    human = s.get("human")
    if human and human["force_peak_N"] > 0.0:
        print(
            f"  the human's force on the bag: RMS {human['force_rms_N']:.2f} N, peak "
            f"{human['force_peak_N']:.2f} N; work {human['work_positive_J']:.3f} J "
            f"(net {human['work_net_J']:.3f} J)"
        )
    for policy, points in s["uncertainty"]["points"].items():
        print(
            f"  {policy} x2 stiffness at "
            + ", ".join(f"{p['name']} {p['stiffness']['x2']:.3g}" for p in points)
            + " N/m"
        )
    written = ["summary.json", "scenario.toml", *(f"figures/{p.name}" for p in figures)]
    if video:
        written.append("side.mp4")
    if recording:
        written.append("recording.rrd")
    print(f"  wrote into {out_dir}: {', '.join(written)}")
    if recording:
        print(f"  open it: wam-mic view {shlex.quote(str(out_dir / 'recording.rrd'))}")


def _list(args) -> int:
    from wam_mic.assets import SCENARIOS_ENV, scenario_dirs
    from wam_mic.experiments.scenario import scenarios_in

    if args.folder is not None:
        if not args.folder.is_dir():
            raise InputError(f"{args.folder}: no such folder")
        folders = [args.folder]
    else:
        folders = scenario_dirs()
    scenarios: dict[str, str] = {}
    for folder in folders:
        for name, description in scenarios_in(folder).items():
            scenarios.setdefault(name, description)  # the first folder's wins, as in `run`
    if not scenarios:
        looked = ", ".join(str(f) for f in folders) or f"nowhere (set ${SCENARIOS_ENV})"
        raise InputError(f"no scenarios (*.toml) in {looked}")
    width = max(map(len, scenarios))
    for name, description in scenarios.items():
        print(f"{name:<{width}}  {description}")
    return EXIT_OK


PATH_SEPARATORS = frozenset(sep for sep in ("/", os.sep, os.altsep) if sep)


def _demos(args) -> int:
    """``demos record``: record one demonstration per seed into ``--out`` as
    ``PREFIX_SEED.npz``; ``demos synthetic``: :func:`_synthetic`. Every argument and every
    target is checked before the scene is built: a seed outside 0..2**63 - 1, a prefix
    with a path separator or ``..`` (it would name a file outside ``--out``), an ``--out``
    that is a file or under one, a target that is a folder, or (without ``--force``) an
    existing target is exit 2, nothing written."""
    if args.demos_command == "synthetic":
        return _synthetic(args)
    from wam_mic._validate import seed as check_seed

    prefix = args.prefix
    if PATH_SEPARATORS & set(prefix) or ".." in prefix or "\0" in prefix:
        raise InputError(
            f"--prefix: {prefix!r} must be a file name prefix, without a path separator, "
            "'..' or a NUL byte (the files go into --out)"
        )
    for seed in args.seeds:  # all of them before any is recorded
        check_seed(seed, "--seeds")
    twice = next((seed for seed in args.seeds if args.seeds.count(seed) > 1), None)
    if twice is not None:  # its file would be recorded twice, the second over the first
        raise InputError(f"--seeds: {twice} is given twice; each seed is one file")
    out_dir = args.out
    _check_parents(out_dir, "--out")
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out: {out_dir} is not a folder")
    targets = [out_dir / f"{prefix}_{seed}.npz" for seed in args.seeds]
    for path in targets:
        if path.is_dir():
            raise InputError(f"{path}: is a folder; --force overwrites only files")
    existing = [str(path) for path in targets if path.exists()]
    if existing and not args.force:
        raise InputError(f"{existing[0]}: exists; --force overwrites it")
    from wam_mic.robot import robot_description
    from wam_mic.sim.scene import SceneConfig, build_scene
    from wam_mic.sim.teaching import record_demonstration

    robot_description(args.robot, "--robot")
    recorded: list[int] = []
    try:
        scene = build_scene(SceneConfig(robot=args.robot, hand_impedance=None))
        for seed, path in zip(args.seeds, targets, strict=True):
            record_demonstration(seed, scene=scene).save(path)
            recorded.append(seed)
            print(f"recorded seed {seed}: {path}")
    except (KeyboardInterrupt, Terminated) as exc:
        word, code = (
            ("interrupted", EXIT_SIGINT)
            if isinstance(exc, KeyboardInterrupt)
            else ("terminated", EXIT_SIGTERM)
        )
        print(f"wam-mic: {word}{_recorded_on_disk(args, recorded)}", file=sys.stderr)
        return code
    return EXIT_OK


def _recorded_on_disk(args, recorded: list[int]) -> str:
    """What an interrupted ``demos record`` leaves, as the end of the sentence that starts
    "interrupted" (or "terminated"), punctuated as ``sweep`` words it: the files of
    the seeds ``recorded`` (each whole: :meth:`~wam_mic.demos.Demonstration.save` writes
    atomically; a file being written when the signal came is left as it was) and the
    ``--seeds`` that would record the rest."""
    if not recorded:
        return "; no demonstration recorded; nothing written"
    pattern = args.out / f"{args.prefix}_<seed>.npz"
    rest = " ".join(str(seed) for seed in args.seeds[len(recorded) :])
    return (
        f": {len(recorded)} of {len(args.seeds)} demonstrations recorded, each whole, in "
        f"{pattern} (seeds {' '.join(map(str, recorded))}); record the rest with --seeds {rest}"
    )


DEMONSTRATION_SUFFIXES = (".npz", ".csv")
"""The suffixes ``demos synthetic`` writes (any case), the formats
:func:`wam_mic.demos.load_demonstration` reads."""


def _check_parents(path: Path, field: str) -> None:
    """Raise :class:`InputError` naming ``field`` unless ``path`` is a name a file or
    folder can take: no NUL byte, and its nearest existing ancestor a folder."""
    if "\0" in str(path):
        raise InputError(f"{field}: {str(path)!r} holds a NUL byte")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{field}: {path}: {parent} is a file, not a folder")
            return


def _check_target(path: Path, force: bool, field: str) -> None:
    """Raise :class:`InputError` unless the file ``path`` may be written: its parents as
    :func:`_check_parents` asks, not a folder, and not an existing file without ``force``."""
    _check_parents(path, field)
    if path.is_dir():
        raise InputError(f"{path}: is a folder; {field} names the file to write")
    if path.exists() and not force:
        raise InputError(f"{path}: exists; --force overwrites it")


def _synthetic(args) -> int:
    """``demos synthetic OUT``: write the seeded synthetic demonstration to ``OUT``, an NPZ
    or a CSV by its suffix; an existing ``OUT`` is overwritten only with ``--force``."""
    from wam_mic._validate import seed
    from wam_mic.demos.synthetic import bag_carrying_demonstration, check_rate

    if args.out.suffix.lower() not in DEMONSTRATION_SUFFIXES:
        raise InputError(
            f"{args.out}: OUT must end in .npz or .csv (the format written), "
            f"got {args.out.suffix or 'no suffix'}"
        )
    _check_target(args.out, args.force, "OUT")
    rate = check_rate(args.rate, "--rate")
    path = bag_carrying_demonstration(seed(args.seed, "--seed"), rate).save(args.out)
    print(f"wrote {path}")
    return EXIT_OK


def _robot(args) -> int:
    """``robot list``: the registered arms. ``robot export NAME OUT.xml``: the arm alone
    (:func:`wam_mic.sim.scene.arm.export_arm`), its meshes referenced by absolute path; an
    existing file is replaced only with ``--force``."""
    from wam_mic.robot.description import ROBOTS, robot_description

    if args.robot_command == "list":
        width = max(map(len, ROBOTS))
        for name, known in ROBOTS.items():
            print(f"{name:<{width}}  {known.title}, {known.n_joints} joints, {known.model.path}")
        return EXIT_OK
    description = robot_description(args.name, field="NAME")
    out = args.out
    if out.suffix != ".xml":
        raise InputError(f"{out}: OUT.xml must end in .xml")
    _check_parents(out, "OUT.xml")  # its folder may not be a file
    if out.is_dir():
        raise InputError(f"{out}: is a folder; OUT.xml names the file to write")
    if out.exists() and not args.force:
        raise InputError(f"{out}: exists; --force replaces it")
    from wam_mic.robot.arm import ArmModel
    from wam_mic.sim.scene.arm import export_arm

    try:
        arm = ArmModel(description)
        export_arm(description, arm.q_home, out)
    except FileNotFoundError as exc:
        raise InputError(f"robot {args.name!r}: {exc}") from None
    print(f"wrote {out}")
    return EXIT_OK


def _sweep(args) -> int:
    from wam_mic.sweeps.cli import run_sweep_command

    # Either signal stops the sweep with its finished variants kept and tabulated; the
    # sweep says itself how many finished and where (this module's Terminated: the class
    # of the handler installed by main, whatever name this module was imported under).
    stops = {
        KeyboardInterrupt: ("interrupted", EXIT_SIGINT),
        Terminated: ("terminated", EXIT_SIGTERM),
    }
    return run_sweep_command(args, stops)


def _view(args) -> int:
    """Show the recording until the viewer exits (its exit code) or a signal stops it: the
    viewer closed (:func:`wam_mic.review.view`), "stopped viewing PATH", 130 or 143."""
    from wam_mic.review import view

    try:
        code = view(args.path, web=True if args.web else None, wait=True)
        assert isinstance(code, int)  # with wait=True, view returns the viewer's exit code
        return code
    except KeyboardInterrupt:
        print(f"wam-mic: stopped viewing {args.path} (interrupted)", file=sys.stderr)
        return EXIT_SIGINT
    except Terminated:
        print(f"wam-mic: stopped viewing {args.path} (terminated)", file=sys.stderr)
        return EXIT_SIGTERM


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code: 0 success, 1 the environment refused a write
    (disk full, a file-size limit, permission: one line, the previous outputs intact),
    2 bad input, 3 a run that went wrong (its summary says why), 130 on SIGINT and 143 on
    SIGTERM (nothing written; ``sweep`` and ``demos record`` keep what they finished and
    say what and where)."""
    args = _parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        commands = {
            "run": _run,
            "list": _list,
            "demos": _demos,
            "view": _view,
            "sweep": _sweep,
            "robot": _robot,
        }
        return commands[args.command](args)
    except InputError as exc:
        print(f"wam-mic: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except StorageError as exc:
        print(f"wam-mic: error: {exc}", file=sys.stderr)
        return EXIT_ENVIRONMENT
    except OSError as exc:
        if exc.errno not in ENVIRONMENT_ERRNOS:
            raise  # a bug, not the machine: keep its traceback
        where = f" ({exc.filename})" if exc.filename else ""
        print(f"wam-mic: error: {reason(exc)}{where}", file=sys.stderr)
        return EXIT_ENVIRONMENT
    except KeyboardInterrupt:
        print(f"wam-mic: interrupted {_clock}; nothing written", file=sys.stderr)
        return EXIT_SIGINT
    except Terminated:
        print(f"wam-mic: terminated {_clock}; nothing written", file=sys.stderr)
        return EXIT_SIGTERM
    finally:
        signal.signal(signal.SIGTERM, previous)


M_MMAP_THRESHOLD = -3
"""glibc's ``mallopt`` parameter: allocations at least this large are mapped, not heaped."""


def _return_freed_arrays(threshold: int = 128 * 1024) -> bool:
    """Fix glibc's mmap threshold at ``threshold`` bytes [B]; return whether it was set.

    glibc raises the threshold to the size of each mapped block it frees (up to 32 MiB, its
    limit), so after the first large temporary, NumPy's later arrays of up to that size come
    from the heap and stay resident when freed: the temporaries of the summary and of the
    recording's sample selection. Fixed, every array above ``threshold`` is mapped on its
    own and returned when freed. Nothing happens on a C library without ``mallopt``.
    """
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, threshold))


def entry_point() -> None:
    """The console script: exit with :func:`main`'s code.

    A process of its own: on a headless machine it loads no OpenGL backend it does not use
    (:func:`wam_mic.sim.gl.no_backend_at_import`), and freed arrays go back to the system
    (:func:`_return_freed_arrays`).
    """
    from wam_mic.sim import gl

    gl.no_backend_at_import()
    _return_freed_arrays()
    try:
        code = main()
        sys.stdout.flush()
    except BrokenPipeError:  # output piped into e.g. `head`, which stopped reading
        sys.stdout = None
        code = EXIT_OK
    sys.exit(code)


if __name__ == "__main__":
    entry_point()
