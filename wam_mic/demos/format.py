"""The demonstration file format: time, human-hand position, EE position and EE velocity.

An NPZ file (``numpy.savez``) with four arrays, all in the task frame (the robot's frame 0 at
the shoulder, libbarrett's convention) and SI units:

========== ======== ======= ================================================
key        shape    unit    meaning
========== ======== ======= ================================================
``time``   (T,)     s       sample times, strictly increasing
``hand``   (T, 3)   m       human (right) hand position, the GP input
``x``      (T, 3)   m       robot end-effector position
``xd``     (T, 3)   m/s     robot end-effector linear velocity
========== ======== ======= ================================================

plus an optional 0-d string array ``meta`` (free text: how it was made, the seed). A CSV file
with the header ``time,hand_1,hand_2,hand_3,x_1,x_2,x_3,xd_1,xd_2,xd_3`` is imported by
:func:`load_demonstration` as well.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wam_mic._validate import finite_array
from wam_mic.errors import InputError

CSV_COLUMNS = ("time", "hand_1", "hand_2", "hand_3", "x_1", "x_2", "x_3", "xd_1", "xd_2", "xd_3")


@dataclass(frozen=True)
class Demonstration:
    """One demonstration of the task; see the module docstring for the frame and units."""

    time: np.ndarray
    """Sample times, shape (T,), [s], strictly increasing."""
    hand: np.ndarray
    """Human hand position, shape (T, 3), [m]."""
    x: np.ndarray
    """EE position, shape (T, 3), [m]."""
    xd: np.ndarray
    """EE linear velocity, shape (T, 3), [m/s]."""
    meta: str = ""
    """Free-text provenance (generator, seed)."""

    def __post_init__(self) -> None:
        validate_arrays(self.time, self.hand, self.x, self.xd, source="demonstration")
        for name in ("time", "hand", "x", "xd"):
            object.__setattr__(self, name, np.array(getattr(self, name), dtype=float))

    def __len__(self) -> int:
        return len(self.time)

    @property
    def duration(self) -> float:
        """``time[-1] - time[0]``, [s]."""
        return float(self.time[-1] - self.time[0])

    def save(self, path: str | os.PathLike) -> Path:
        """Write the NPZ file atomically (a temporary file renamed into place)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(
            tmp, time=self.time, hand=self.hand, x=self.x, xd=self.xd, meta=np.array(self.meta)
        )
        os.replace(tmp, path)
        return path


def validate_arrays(time, hand, x, xd, *, source: str) -> None:
    """Raise :class:`InputError` naming ``source`` and the field unless the arrays form a demo."""
    time = finite_array(time, f"{source}: time", ndim=1)
    if len(time) < 2:
        raise InputError(f"{source}: time: need at least 2 samples, got {len(time)}")
    if np.any(np.diff(time) <= 0.0):
        raise InputError(f"{source}: time: must be strictly increasing")
    for name, value in (("hand", hand), ("x", x), ("xd", xd)):
        array = finite_array(value, f"{source}: {name}", ndim=2)
        if array.shape != (len(time), 3):
            raise InputError(
                f"{source}: {name}: expected shape ({len(time)}, 3), got {array.shape}"
            )


def load_demonstration(path: str | os.PathLike) -> Demonstration:
    """Load and validate a demonstration from an NPZ or CSV file.

    Raises:
        InputError: the file is missing, unreadable, or its content is not a valid
            demonstration; the message names the file and the field.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such demonstration file")
    if path.suffix.lower() == ".csv":
        return _load_csv(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [key for key in ("time", "hand", "x", "xd") if key not in data]
            if missing:
                raise InputError(f"{path}: missing array(s) {', '.join(missing)}")
            arrays = {key: np.array(data[key], dtype=float) for key in ("time", "hand", "x", "xd")}
            meta = str(data["meta"]) if "meta" in data else ""
    except InputError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        reason = str(exc) or type(exc).__name__
        raise InputError(f"{path}: not a readable NPZ demonstration ({reason})") from None
    validate_arrays(**arrays, source=str(path))
    return Demonstration(**arrays, meta=meta)


def _load_csv(path: Path) -> Demonstration:
    with open(path, encoding="utf-8") as stream:
        header = [name.strip() for name in stream.readline().strip().split(",")]
    if tuple(header) != CSV_COLUMNS:
        raise InputError(f"{path}: header must be {','.join(CSV_COLUMNS)}, got {','.join(header)}")
    try:
        table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise InputError(f"{path}: not a numeric CSV table ({exc})") from None
    if table.shape[1] != len(CSV_COLUMNS):
        raise InputError(f"{path}: expected {len(CSV_COLUMNS)} columns, got {table.shape[1]}")
    arrays = dict(time=table[:, 0], hand=table[:, 1:4], x=table[:, 4:7], xd=table[:, 7:10])
    validate_arrays(**arrays, source=str(path))
    return Demonstration(**arrays, meta=f"imported from {path.name}")
