"""``wam-mic sweep``: run a sweep file's variants and tabulate them.

Exit codes: 0 every variant ok; 1 the environment refused a write
(:class:`~wam_mic.errors.StorageError`, raised for the caller to print as one line); 2 bad
sweep input (:class:`~wam_mic.errors.InputError`, raised for the caller to print as one
line, nothing written): a bad file, variant or option, more than
:data:`~wam_mic.sweeps.spec.MAX_VARIANTS` variants without ``--allow-large``, an ``--out``
holding files wam_mic did not write or that another sweep or run is writing, no ``--out``
and a sweep file whose name is not a plain file name (``..toml``), or an ``--address``
where nothing answers; 3 some
variant failed or is degraded (status other than ``"ok"``); 130 interrupted by SIGINT and
143 by SIGTERM (when the caller maps its SIGTERM exception so: see
:func:`run_sweep_command`), the finished variants kept and tabulated, and one line on
stderr saying how many and where.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path

from wam_mic.errors import InputError
from wam_mic.experiments.scenario import check_name
from wam_mic.sweeps.executor import (
    BACKENDS,
    SweepReport,
    check_backend,
    default_workers,
    execute,
    plan,
)
from wam_mic.sweeps.spec import MAX_VARIANTS, check_size, iter_variants, load_sweep

EXIT_OK, EXIT_FAILED_VARIANTS, EXIT_INTERRUPTED = 0, 3, 130
DEFAULT_OUT = Path("runs") / "sweeps"
"""Parent of a sweep's default output folder (``runs/sweeps/<sweep>``)."""

Stops = Mapping[type[BaseException], tuple[str, int]]
"""The exceptions that stop a sweep cleanly, each with the word that reports it and the
exit code: ``{KeyboardInterrupt: ("interrupted", 130)}``."""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``sweep`` command to ``subparsers`` (an ``add_subparsers()`` result)."""
    sweep = subparsers.add_parser(
        "sweep", help="run a sweep of scenario variants in parallel and tabulate the results"
    )
    configure(sweep)
    return sweep


def configure(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``sweep`` command's arguments to ``parser``."""
    parser.add_argument(
        "sweep", metavar="SWEEP", help="a sweep TOML file or a bundled sweep's name"
    )
    parser.add_argument(
        "--workers", type=int, help=f"parallel runs (default: the cores, {default_workers()})"
    )
    parser.add_argument("--backend", choices=BACKENDS, default="local", help="default: local")
    parser.add_argument(
        "--address", help="with --backend ray: an existing cluster's address (HOST:PORT)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        help=f"output folder: absent, empty or a sweep's (default: {DEFAULT_OUT}/<sweep>)",
    )
    parser.add_argument(
        "--recordings", action="store_true", help="also write each run's figures and recording.rrd"
    )
    parser.add_argument(
        "--no-figures",
        action="store_true",
        help="skip the sweep's figures/ (and the frontier study's figure): the tables only, "
        "an earlier invocation's figures removed; independent of --recordings",
    )
    parser.add_argument(
        "--rate", type=float, default=100.0, help="recording samples per simulated second [Hz]"
    )
    parser.add_argument(
        "--dry-run", action="store_true", help="resolve and validate every variant; run nothing"
    )
    parser.add_argument(
        "--allow-large",
        action="store_true",
        help=f"lift the bound of {MAX_VARIANTS:,} variants (wam_mic.sweeps.spec.MAX_VARIANTS)",
    )
    return parser


def run_sweep_command(args: argparse.Namespace, stops: Stops | None = None) -> int:
    """Run ``wam-mic sweep``; return the exit code (see the module's docstring).

    ``stops``: the exceptions that stop the sweep cleanly (default SIGINT's
    ``KeyboardInterrupt``, exit 130); the CLI adds its SIGTERM exception (exit 143). When
    one is raised, the finished variants are kept and tabulated, and one line on stderr says
    how many finished and where they are.

    Raises:
        InputError: a bad sweep file, base scenario, variant or option, or an ``--out``
            that is not a sweep's (exit 2, nothing written).
        StorageError: a write failed (exit 1).
    """
    stops = stops or {KeyboardInterrupt: ("interrupted", EXIT_INTERRUPTED)}
    out_dir: Path | None = None
    try:
        sweep = load_sweep(args.sweep)
        if not args.rate > 0 or args.rate == float("inf"):
            raise InputError(
                f"--rate: must be a positive number of samples per second, got {args.rate}"
            )
        check_backend(args.backend, args.workers, args.address)
        if args.out is None:  # the name becomes a folder: runs/sweeps/<name>
            check_name(sweep.name, f"{sweep.path}: the sweep's name (its file's name)")
        out_dir = args.out or DEFAULT_OUT / sweep.name
        if out_dir.exists() and not out_dir.is_dir():
            raise InputError(f"--out: {out_dir} is not a folder")
        check_size(sweep, None if args.allow_large else MAX_VARIANTS)
        if args.dry_run:
            _print_plan(sweep, out_dir, args.recordings)
            return EXIT_OK
        variants = tuple(iter_variants(sweep, out_dir / "runs"))
        report = execute(
            sweep,
            variants,
            out_dir,
            backend=args.backend,
            workers=args.workers,
            address=args.address,
            recordings=args.recordings,
            rate=args.rate,
            figures=not args.no_figures,
            say=print,
            interrupts=tuple(stops),
        )
    except tuple(stops) as exc:  # before or after the runs: what is on disk is kept
        word, code = _stop(stops, exc)
        print(f"wam-mic: {word}; {_finished_on_disk(out_dir)}", file=sys.stderr)
        return code
    _print_report(sweep.name, report)
    if report.stopped_by is not None:
        word, code = _stop(stops, report.stopped_by)
        finished = sum(report.statuses.values())
        print(
            f"wam-mic: {word}: {finished} of {report.variants} variants finished, kept in "
            f"{report.out_dir / 'runs'} and tabulated in {report.out_dir / 'results.csv'}; "
            "run the sweep again to resume",
            file=sys.stderr,
        )
        return code
    return EXIT_FAILED_VARIANTS if report.failures else EXIT_OK


def _stop(stops: Stops, exc: BaseException | type[BaseException]) -> tuple[str, int]:
    kind = exc if isinstance(exc, type) else type(exc)
    return next(value for key, value in stops.items() if issubclass(kind, key))


def _finished_on_disk(out_dir: Path | None) -> str:
    """What an interrupted sweep leaves in ``out_dir``, as the end of a sentence."""
    done = sorted(out_dir.glob("runs/*/summary.json")) if out_dir is not None else []
    if not done:
        return "no variant finished"
    assert out_dir is not None
    return (
        f"{len(done)} finished variant(s) are kept in {out_dir / 'runs'}; run the sweep "
        "again to resume and tabulate them"
    )


def _print_plan(sweep, out_dir: Path, recordings: bool = False) -> None:
    """The dry run: the count first, from the axes alone; then each variant as it is
    resolved and validated; then how many are done in ``out_dir`` with their inputs now."""
    print(
        f"{sweep.name}: {sweep.size:,} variants ({sweep.shape()}) on {_bases(sweep)}; "
        "resolving and validating each",
        flush=True,
    )
    variants = []
    for variant in iter_variants(sweep, out_dir / "runs"):
        print(f"  {variant.index:>4}  {variant.hash}  {variant.describe(sweep.axes)}", flush=True)
        variants.append(variant)
    planned = plan(variants, out_dir / "runs", recordings=recordings)
    for variant, why in planned.rerun:
        print(f"  variant {variant.index} ({variant.hash}) would run again: {why}")
    print(
        f"{sweep.name}: {len(variants)} variants valid; {len(planned.done)} done before in "
        f"{out_dir} with the same inputs, {len(planned.todo)} to run"
    )


def _bases(sweep) -> str:
    """The base scenarios' names: the file's ``base``, or those its axes set."""
    return ", ".join(dict.fromkeys(path.stem for _, path in sweep.bases)) or sweep.base.stem


def _print_report(name: str, report: SweepReport) -> None:
    counts = ", ".join(f"{n} {status}" for status, n in sorted(report.statuses.items()))
    rate, steady = report.runs_per_minute, report.steady_runs_per_minute
    speed = f": {rate:.1f} runs/min" if rate is not None else ""
    if steady is not None:
        speed += f", {steady:.1f} once the workers were up"
    if report.loop_bound_ratio is not None:
        speed += (
            f" = {report.loop_bound_ratio:.0%} of the loop-only bound "
            f"({report.loop_bound_runs_per_minute:.1f}: the runs' loops alone, "
            f"{report.steady_loop_s:.1f} s over the workers)"
        )
    where = f"{report.backend}, {report.workers} worker{'s' if report.workers > 1 else ''}"
    distinct = len(set(report.hashes)) if report.hashes else report.variants
    same = f" ({distinct} distinct: identical ones run once)" if distinct < report.variants else ""
    print(
        f"{name}: {report.variants} variants{same}, {report.ran} run, "
        f"{report.skipped} done before; "
        f"{counts or 'none finished'}; {report.elapsed_s:.1f} s{speed} ({where})"
    )
    for index, digest, status, error in report.failures[:10]:
        print(f"  variant {index} ({digest}) {status}: {error}")
    if len(report.failures) > 10:
        print(f"  ... and {len(report.failures) - 10} more (results.csv, status)")
    figures = sum(1 for p in report.files if p.suffix == ".png")
    figures_gone = len({p.stem for p in report.removed if p.parent.name == "figures"})
    stale = [f"{figures_gone} earlier figure(s)"] if figures_gone else []
    stale += [p.name for p in report.removed if p.parent.name != "figures"]
    gone = f"; removed {', '.join(stale)} not drawn again" if stale else ""
    tables = [p.name for p in report.files if p.parent == report.out_dir]  # a study's too
    wrote = ", ".join([*tables, f"{figures} figure(s)"]) + gone
    print(f"  wrote into {report.out_dir}: {wrote}")
