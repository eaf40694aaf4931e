"""Sweeps: a scenario run over a grid of variants, in parallel, into one results table.

``load_sweep`` reads a sweep file, ``resolve`` expands and validates its variants (at most
``MAX_VARIANTS`` unless told otherwise, counted before anything is expanded),
``execute`` runs them on a backend (a local process pool or Ray) into ``OUT/runs/<hash>/``
and writes ``OUT/results.parquet``, ``OUT/results.csv`` and ``OUT/figures/``. Each name is
imported from its module when first used (:mod:`wam_mic._lazy`).
"""

from typing import TYPE_CHECKING

from wam_mic._lazy import lazy_exports

if TYPE_CHECKING:
    from wam_mic.sweeps.executor import SweepReport, execute
    from wam_mic.sweeps.spec import (
        MAX_VARIANTS,
        Axis,
        Sweep,
        Variant,
        bundled_sweeps,
        check_size,
        load_sweep,
        resolve,
    )
    from wam_mic.sweeps.table import flatten, read_table

_LAZY = {
    "SweepReport": "wam_mic.sweeps.executor",
    "execute": "wam_mic.sweeps.executor",
    **{
        name: "wam_mic.sweeps.spec"
        for name in (
            "MAX_VARIANTS",
            "Axis",
            "Sweep",
            "Variant",
            "bundled_sweeps",
            "check_size",
            "load_sweep",
            "resolve",
        )
    },
    "flatten": "wam_mic.sweeps.table",
    "read_table": "wam_mic.sweeps.table",
}

__all__ = [
    "MAX_VARIANTS",
    "Axis",
    "Sweep",
    "SweepReport",
    "Variant",
    "bundled_sweeps",
    "check_size",
    "execute",
    "flatten",
    "load_sweep",
    "read_table",
    "resolve",
]

__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
