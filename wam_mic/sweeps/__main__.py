"""``python -m wam_mic.sweeps SWEEP ...``: the ``wam-mic sweep`` command on its own."""

from __future__ import annotations

import argparse
import sys

from wam_mic.errors import InputError
from wam_mic.sweeps.cli import EXIT_OK, configure, run_sweep_command


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the sweep; bad input prints one line and returns 2."""
    parser = configure(argparse.ArgumentParser(prog="python -m wam_mic.sweeps"))
    args = parser.parse_args(argv)
    try:
        return run_sweep_command(args)
    except InputError as exc:
        print(f"wam-mic: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    try:
        code = main()
        sys.stdout.flush()
    except BrokenPipeError:  # output piped into e.g. `head`, which stopped reading
        sys.stdout = None
        code = EXIT_OK
    sys.exit(code)
