"""``wam-mic sweep``: run a sweep file's variants and tabulate them.

Exit codes: 0 every variant ok; 2 bad sweep input (:class:`~wam_mic.errors.InputError`,
raised for the caller to print as one line, nothing written); 3 some variant failed or is
degraded (status other than ``"ok"``); 130 interrupted by SIGINT (what was done is kept).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from wam_mic.errors import InputError
from wam_mic.sweeps.execute import BACKENDS, SweepReport, check_backend, default_workers, execute
from wam_mic.sweeps.spec import load_sweep, resolve

EXIT_OK, EXIT_FAILED_VARIANTS, EXIT_INTERRUPTED = 0, 3, 130
DEFAULT_OUT = Path("runs") / "sweeps"
"""Parent of a sweep's default output folder (``runs/sweeps/<sweep>``)."""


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
    parser.add_argument("--address", help="with --backend ray: an existing cluster's address")
    parser.add_argument("--out", type=Path, help=f"output folder (default: {DEFAULT_OUT}/<sweep>)")
    parser.add_argument(
        "--recordings", action="store_true", help="also write each run's figures and recording.rrd"
    )
    parser.add_argument(
        "--rate", type=float, default=100.0, help="recording samples per simulated second [Hz]"
    )
    parser.add_argument(
        "--dry-run", action="store_true", help="resolve and validate every variant; run nothing"
    )
    return parser


def run_sweep_command(args: argparse.Namespace) -> int:
    """Run ``wam-mic sweep``; return the exit code (see the module's docstring).

    Raises:
        InputError: a bad sweep file, base scenario, variant or option (exit 2, nothing
            written).
    """
    try:
        sweep = load_sweep(args.sweep)
        if not args.rate > 0 or args.rate == float("inf"):
            raise InputError(
                f"--rate: must be a positive number of samples per second, got {args.rate}"
            )
        check_backend(args.backend, args.workers, args.address)
        out_dir = args.out or DEFAULT_OUT / sweep.name
        if out_dir.exists() and not out_dir.is_dir():
            raise InputError(f"--out: {out_dir} is not a folder")
        variants = resolve(sweep, out_dir / "runs")
        if args.dry_run:
            _print_plan(sweep, variants, out_dir)
            return EXIT_OK
        report = execute(
            sweep,
            variants,
            out_dir,
            backend=args.backend,
            workers=args.workers,
            address=args.address,
            recordings=args.recordings,
            rate=args.rate,
        )
    except KeyboardInterrupt:  # before the runs started: nothing to keep
        return EXIT_INTERRUPTED
    _print_report(sweep.name, report)
    if report.interrupted:
        return EXIT_INTERRUPTED
    return EXIT_FAILED_VARIANTS if report.failures else EXIT_OK


def _print_plan(sweep, variants, out_dir: Path) -> None:
    from wam_mic.sweeps.execute import is_done

    done = sum(is_done(out_dir / "runs" / v.hash) for v in variants)
    axes = " x ".join(f"{a.name} ({len(a.values)})" for a in sweep.axes) or "no axis"
    print(
        f"{sweep.name}: {len(variants)} variants valid ({sweep.mode} of {axes}, "
        f"{sweep.repeats} repeat(s)) on {sweep.base.stem}; {done} already done in {out_dir}"
    )
    for variant in variants:
        print(f"  {variant.index:>4}  {variant.hash}  {variant.describe(sweep.axes)}")


def _print_report(name: str, report: SweepReport) -> None:
    counts = ", ".join(f"{n} {status}" for status, n in sorted(report.statuses.items()))
    rate, steady = report.runs_per_minute, report.steady_runs_per_minute
    speed = f": {rate:.1f} runs/min" if rate is not None else ""
    if steady is not None:
        speed += f", {steady:.1f} once the workers were up"
    where = f"{report.backend}, {report.workers} worker{'s' if report.workers > 1 else ''}"
    print(
        f"{name}: {report.variants} variants, {report.ran} run, {report.skipped} done before; "
        f"{counts or 'none finished'}; {report.elapsed_s:.1f} s{speed} ({where})"
    )
    for index, digest, status, error in report.failures[:10]:
        print(f"  variant {index} ({digest}) {status}: {error}")
    if len(report.failures) > 10:
        print(f"  ... and {len(report.failures) - 10} more (results.csv, status)")
    if report.interrupted:
        print("  interrupted: the finished variants are kept; run the sweep again to resume")
    figures = sum(1 for p in report.files if p.suffix == ".png")
    print(f"  wrote into {report.out_dir}: results.parquet, results.csv, {figures} figure(s)")
