"""``python -m wam_mic.sweeps SWEEP ...``: ``wam-mic sweep SWEEP ...``, through the same CLI."""

from __future__ import annotations

import sys

from wam_mic.cli import entry_point
from wam_mic.cli import main as cli_main


def main(argv: list[str] | None = None) -> int:
    """``wam-mic sweep`` with ``argv`` (default: this process's arguments); its exit code."""
    return cli_main(["sweep", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.argv[1:1] = ["sweep"]
    entry_point()
