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
:func:`load_demonstration` as well, and :meth:`Demonstration.save` writes one for a ``.csv``
name (without ``meta``).
"""

from __future__ import annotations

import math
import os
import warnings
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wam_mic._validate import finite_array
from wam_mic.assets import BUNDLED_PREFIX, resolve_path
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
        """Write ``path`` (folders created) whole or not at all
        (:func:`wam_mic.storage.atomic_path`); return it.

        The format is the one :func:`load_demonstration` reads from that name: a CSV of
        :data:`CSV_COLUMNS` for a ``.csv`` suffix (any case; each number in its shortest
        round-trip form, so the loader reads back the same float64 values; :attr:`meta` is
        not kept, a CSV has no place for it), an NPZ otherwise.

        Raises:
            StorageError: the write failed (disk full, a file-size limit, permission); the
                message names ``path``, which is left as it was.
        """
        from wam_mic.storage import atomic_path, write_text

        path = Path(path)
        if path.suffix.lower() == ".csv":
            return write_text(path, self.csv_text())
        # An open file rather than a name: np.savez would append ".npz" to a name without it.
        with atomic_path(path) as tmp, open(tmp, "wb") as stream:
            np.savez(
                stream,
                time=self.time,
                hand=self.hand,
                x=self.x,
                xd=self.xd,
                meta=np.array(self.meta),
            )
        return path

    def csv_text(self) -> str:
        """The demonstration as CSV text: the header :data:`CSV_COLUMNS`, then one row a
        sample, ``\\n``-terminated, each number as Python's ``repr`` of its float64 (the
        shortest text that reads back as the same value; at most
        :data:`CSV_MAX_LINE_BYTES` a row)."""
        table = np.column_stack([self.time, self.hand, self.x, self.xd])
        rows = (",".join(map(repr, row)) for row in table.tolist())
        return "\n".join([",".join(CSV_COLUMNS), *rows]) + "\n"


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


ARRAYS = ("time", "hand", "x", "xd")
"""The arrays of a demonstration file, in CSV column order."""

MAX_SAMPLES = 2_000_000
"""The most samples a demonstration file may hold: the bound of a run's ticks,
:data:`wam_mic.experiments.runner.MAX_TICKS` (2000 s at 1 kHz). A run plays a demonstration
back on its own clock and learns from its samples, so a file denser or longer than the
longest default run adds nothing a run can use; at the bound its arrays take
:data:`BYTES_PER_SAMPLE` ``* MAX_SAMPLES`` = 160 MB in memory, which the loader holds whole.
:func:`load_demonstration` checks it before reading any array: an NPZ from its arrays' .npy
headers, a CSV from its size and its line count."""

BYTES_PER_SAMPLE = 8 * (1 + 3 + 3 + 3)
"""float64 bytes per sample: time, hand, x, xd."""

MAX_META_BYTES = 1 << 20
"""The most bytes of an NPZ's ``meta`` (free text, read whole): 1 MiB, a thousand times the
provenance line :meth:`Demonstration.save` writes."""

CSV_MAX_LINE_BYTES = 256
"""Bytes of the longest CSV row of ten numbers written in their shortest round-trip form:
at most 24 characters each (``-2.2250738585072014e-308``), nine commas and ``\\r\\n``, 251
bytes; so :data:`MAX_SAMPLES` rows and a header take at most ``CSV_MAX_LINE_BYTES *
(MAX_SAMPLES + 1)`` bytes (512 MB), and a larger file is refused before it is read."""

_NPY_MAGIC = b"\x93NUMPY"


def load_demonstration(path: str | os.PathLike) -> Demonstration:
    """Load and validate a demonstration from an NPZ or CSV file.

    ``path`` may name a bundled demonstration from any folder,
    ``"bundled:data/transport_demo_0.npz"``, as scenarios and outputs name them.

    The size is checked first (at most :data:`MAX_SAMPLES` samples), from the NPZ's array
    headers or the CSV's size and line count, before any array is read.

    Raises:
        InputError: the file is missing, unreadable, too large, or its content is not a
            valid demonstration; the message names the file and the field.
    """
    path = _demonstration_file(path)
    if path.suffix.lower() == ".csv":
        return _load_csv(path)
    arrays, meta = _load_npz(path, ARRAYS)
    validate_arrays(**arrays, source=str(path))
    return Demonstration(**arrays, meta=meta)


def demonstration_duration(path: str | os.PathLike) -> float:
    """``time[-1] - time[0]`` [s] of the demonstration file ``path``, the duration a run
    that plays it back takes by default; of an NPZ only ``time`` is read (after the size
    checks of :func:`load_demonstration`), of a CSV the whole file.

    Raises:
        InputError: as :func:`load_demonstration`, for the file or its ``time``.
    """
    path = _demonstration_file(path)
    if path.suffix.lower() == ".csv":
        return _load_csv(path).duration
    time = _load_npz(path, ARRAYS, read=("time",))[0]["time"]
    time = finite_array(time, f"{path}: time", ndim=1)
    if len(time) < 2:
        raise InputError(f"{path}: time: need at least 2 samples, got {len(time)}")
    if np.any(np.diff(time) <= 0.0):
        raise InputError(f"{path}: time: must be strictly increasing")
    return float(time[-1] - time[0])


def _demonstration_file(path: str | os.PathLike) -> Path:
    """The file ``path`` names (``bundled:REL`` in the bundled scenarios' folder).

    Raises:
        InputError: there is no such file.
    """
    text = os.fspath(path)
    if text.startswith(BUNDLED_PREFIX):
        file = resolve_path(text, Path.cwd())
    else:
        file = Path(text)
    if not file.is_file():
        raise InputError(f"{text}: no such demonstration file")
    return file


def _not_npz(path: Path, reason: str) -> InputError:
    return InputError(f"{path}: not a readable NPZ demonstration ({reason})")


_ZIP_ERRORS = (
    OSError,
    ValueError,
    EOFError,
    zipfile.BadZipFile,
    zlib.error,
    NotImplementedError,
    RuntimeError,
)
"""What reading a malformed zip may raise: a bad header or size (ValueError, EOFError,
BadZipFile), corrupt compressed data (zlib.error), an unsupported compression
(NotImplementedError), an encrypted member (RuntimeError)."""


def _npz_headers(path: Path) -> dict[str, tuple[tuple[int, ...], np.dtype, int]]:
    """Shape, dtype and uncompressed bytes of each ``.npy`` member of the NPZ ``path``,
    from the zip's directory and the members' .npy headers alone (no array is read)."""
    with open(path, "rb") as stream:
        head = stream.read(len(_NPY_MAGIC))
    if head == _NPY_MAGIC:
        raise _not_npz(path, "a single .npy array; numpy.savez writes the NPZ of time, hand, x, xd")
    if not zipfile.is_zipfile(path):
        raise _not_npz(path, "not a zip archive of .npy arrays")
    headers = {}
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            if not info.filename.endswith(".npy"):
                continue
            with archive.open(info) as member:
                version = np.lib.format.read_magic(member)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(member)
                elif version == (2, 0):
                    shape, _, dtype = np.lib.format.read_array_header_2_0(member)
                else:
                    raise ValueError(f"{info.filename}: .npy format {version} is not read here")
            headers[info.filename[: -len(".npy")]] = (shape, dtype, info.file_size)
    return headers


def _load_npz(path: Path, keys, read=None) -> tuple[dict[str, np.ndarray], str]:
    """The float64 arrays ``read`` (default: all ``keys``) of the NPZ ``path`` and its
    ``meta`` text ("" without one; only when all ``keys`` are read), after checking from its
    headers that every one of ``keys`` is there, holds real numbers, and is within
    :data:`MAX_SAMPLES`, and that ``meta`` is within :data:`MAX_META_BYTES`."""
    try:
        headers = _npz_headers(path)
    except InputError:
        raise
    except _ZIP_ERRORS as exc:
        raise _not_npz(path, str(exc) or type(exc).__name__) from None
    missing = [key for key in keys if key not in headers]
    if missing:
        raise InputError(f"{path}: missing array(s) {', '.join(missing)}")
    for key in keys:
        shape, dtype, _ = headers[key]
        if dtype.kind not in "biuf":
            raise InputError(f"{path}: {key}: holds {dtype}, not real numbers")
        per_sample = 1 if key == "time" else 3
        samples = math.prod(shape) // per_sample if shape else 1
        if samples > MAX_SAMPLES:
            raise InputError(
                f"{path}: {key}: {samples:,} samples (shape {shape}), more than the "
                f"{MAX_SAMPLES:,} a demonstration may hold (MAX_SAMPLES, "
                f"{BYTES_PER_SAMPLE * MAX_SAMPLES / 1e6:.0f} MB in memory)"
            )
    with_meta = read is None and "meta" in headers
    if with_meta and headers["meta"][2] > MAX_META_BYTES:
        raise InputError(
            f"{path}: meta: {headers['meta'][2]:,} bytes, more than the {MAX_META_BYTES:,} "
            "its free text may take"
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: np.array(data[key], dtype=float) for key in (read or keys)}
            meta = str(data["meta"]) if with_meta else ""
    except _ZIP_ERRORS as exc:
        raise _not_npz(path, str(exc) or type(exc).__name__) from None
    return arrays, meta


def _count_lines(path: Path, most: int) -> int:
    """The number of newlines in ``path``, counted by blocks, stopping past ``most``."""
    count = 0
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            count += block.count(b"\n")
            if count > most:
                break
    return count


def _load_csv(path: Path) -> Demonstration:
    size = path.stat().st_size
    if size > CSV_MAX_LINE_BYTES * (MAX_SAMPLES + 1):
        raise InputError(
            f"{path}: {size:,} bytes, more than a CSV of the {MAX_SAMPLES:,} samples a "
            f"demonstration may hold takes ({CSV_MAX_LINE_BYTES} bytes a row; MAX_SAMPLES)"
        )
    if _count_lines(path, MAX_SAMPLES + 1) > MAX_SAMPLES + 1:
        raise InputError(
            f"{path}: more than {MAX_SAMPLES:,} rows, the samples a demonstration may hold "
            "(MAX_SAMPLES)"
        )
    try:
        with open(path, encoding="utf-8") as stream:
            line = stream.readline(4 * CSV_MAX_LINE_BYTES)
        header = [name.strip() for name in line.strip().split(",")]
        if tuple(header) != CSV_COLUMNS:
            raise InputError(
                f"{path}: header must be {','.join(CSV_COLUMNS)}, got {line.strip()[:120]!r}"
            )
        with warnings.catch_warnings():  # no data rows: said below, not as a UserWarning
            warnings.simplefilter("ignore", UserWarning)
            table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 text CSV (byte {exc.start}: {exc.reason})") from None
    except ValueError as exc:
        if isinstance(exc, InputError):
            raise
        reason = " ".join(str(exc).split())[:200]  # one line
        raise InputError(f"{path}: not a numeric CSV table ({reason})") from None
    if table.size == 0:
        raise InputError(f"{path}: no sample after the header; a demonstration needs at least 2")
    if table.shape[1] != len(CSV_COLUMNS):
        raise InputError(f"{path}: expected {len(CSV_COLUMNS)} columns, got {table.shape[1]}")
    arrays = dict(time=table[:, 0], hand=table[:, 1:4], x=table[:, 4:7], xd=table[:, 7:10])
    validate_arrays(**arrays, source=str(path))
    return Demonstration(**arrays, meta=f"imported from {path.name}")
