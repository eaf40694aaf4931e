"""Output folders that never lie and never take what is not theirs.

A run writes into a hidden sibling of its ``--out`` folder, ``.NAME.partial-PID``, and puts
it in place only when everything is written. On Linux the two folders are swapped in one
``renameat2(RENAME_EXCHANGE)`` call, so at every moment ``--out`` holds a whole run, the
previous one or the new one; the previous one, now at ``.NAME.partial-PID``, is then
removed. Elsewhere (or on a file system that cannot exchange) the previous run is renamed
aside to ``.NAME.old-PID`` first; a kill between the two renames leaves no ``--out`` for a
moment, and the next run on that ``--out`` recovers it (see below).

What wam_mic owns. Every folder it commits holds :data:`MANIFEST`, a JSON file naming the
kind of folder (``"run"``, ``"sweep"``) and the files it wrote. ``--out`` may only be:

- absent, or an empty folder;
- a folder holding a manifest of the same kind, and no file the manifest does not list
  (a note a user added to a run folder is never deleted with it); a sweep's manifest lists
  no file, and everything in its folder is taken as the sweep's, since the folder grows
  file by file as variants finish (:func:`owned_files`);
- a run folder written before manifests existed: only the files a run writes
  (:data:`LEGACY_RUN_FILES`), ``summary.json`` among them; a sweep's, only
  :data:`LEGACY_SWEEP_ENTRIES` at its top, ``sweep.json`` among them.

Anything else is refused (:class:`~wam_mic.errors.InputError`, naming the folder and one
foreign file) before anything is simulated or written. A symbolic link as ``--out`` is
followed: the run is written into its target and the link is left as it is. ``--out`` may
not be the current folder or one that holds it.

Leftovers of a killed run (``.NAME.partial-*``, ``.NAME.old-*``) are recognised by the next
run on the same ``--out``: when ``--out`` is missing, the newest complete one (it holds a
manifest) is renamed back into place; the others are removed. Each is reported through the
``say`` callback.

Two writers of one ``--out`` exclude each other through ``fcntl.flock`` on a hidden sibling
``.NAME.lock``, which the kernel releases if the process dies.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import fnmatch
import json
import os
import re
import shutil
import stat
from collections.abc import Callable, Iterator
from pathlib import Path
from types import TracebackType
from typing import Any

from wam_mic.errors import InputError, StorageError
from wam_mic.storage.files import reason, write_text

__all__ = [
    "MANIFEST",
    "RUN_FIGURES",
    "OutputFolder",
    "claim_folder",
    "exchange",
    "folder_lock",
    "read_manifest",
]

MANIFEST = ".wam_mic.json"
"""The file that marks a folder as written by wam_mic: ``{"written_by": "wam_mic",
"kind": ..., "version": ..., "files": [relative paths, "/"-separated]}``."""

RUN_FIGURES = {
    "fig3": "fig3_positions_velocities.png",
    "fig4": "fig4_energy_stiffness_damping.png",
    "fig5": "fig5_perturbation_errors.png",
    "fig6": "fig6_gmm.png",
    "fig7": "fig7_probe_gains.png",
}
"""The file name, in a run's ``figures/``, of each figure a run writes
(:mod:`wam_mic.review.figures`): the only names there that wam_mic replaces or removes."""

LEGACY_RUN_FILES = (
    "summary.json",
    "scenario.toml",
    "recording.rrd",
    "side.mp4",
    *(f"figures/{name}" for name in RUN_FIGURES.values()),
)
"""What a run folder held before manifests, by name: a folder of only these, with a
``summary.json`` of a run's (:func:`_is_legacy_run`), is taken as wam_mic's."""

_RENAME_EXCHANGE = 2  # linux/fs.h
_AT_FDCWD = -100

Say = Callable[[str], None]


def _version() -> str | None:
    from importlib import metadata

    try:
        return metadata.version("wam_mic")
    except metadata.PackageNotFoundError:
        return None


def _files_under(folder: Path) -> list[str]:
    """Relative paths ("/"-separated, sorted) of the files and links under ``folder``, and
    of its empty folders (ending in "/": a folder someone made is something to keep)."""
    found = []
    for root, dirs, files in os.walk(folder):
        base = Path(root).relative_to(folder)
        # A linked folder is listed, not entered: it is not the run's to own.
        links = [d for d in dirs if (Path(root) / d).is_symlink()]
        dirs[:] = [d for d in dirs if d not in links]
        found += [(base / name).as_posix() for name in [*files, *links]]
        if not files and not dirs and not links and root != os.fspath(folder):
            found.append(base.as_posix() + "/")
    return sorted(found)


def read_manifest(folder: Path) -> dict[str, Any] | None:
    """``folder``'s manifest, or ``None`` when it has none (or an unreadable one)."""
    try:
        manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or manifest.get("written_by") != "wam_mic":
        return None
    return manifest


def write_manifest(folder: Path, kind: str, files: list[str]) -> None:
    """Write ``folder``'s manifest (atomically)."""
    manifest = {"written_by": "wam_mic", "kind": kind, "version": _version(), "files": files}
    write_text(folder / MANIFEST, json.dumps(manifest, indent=2) + "\n")


def _is_run_file(name: str) -> bool:
    """Whether ``name`` (relative, "/"-separated) is a name a run gives its files."""
    return any(fnmatch.fnmatchcase(name, pattern) for pattern in LEGACY_RUN_FILES)


def _is_legacy_run(folder: Path, present: list[str]) -> bool:
    """Whether ``folder`` (its files ``present``) is a run folder from before manifests:
    only the names a run writes, and a ``summary.json`` that is a run's (a JSON object
    naming its ``scenario`` and counting its ``ticks``, as every run's summary has)."""
    if "summary.json" not in present or not all(map(_is_run_file, present)):
        return False
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return (
        isinstance(summary, dict)
        and isinstance(summary.get("scenario"), str)
        and isinstance(summary.get("ticks"), int)
    )


LEGACY_SWEEP_ENTRIES = ("sweep.json", "results.csv", "results.parquet", "runs", "figures")
"""What a sweep's folder held at its top before manifests: a folder of only these, with
``sweep.json`` among them, is taken as wam_mic's."""


def _is_legacy_sweep(folder: Path) -> bool:
    entries = {p.name for p in folder.iterdir()}
    return "sweep.json" in entries and entries <= set(LEGACY_SWEEP_ENTRIES)


def _is_ours_by_name(name: str) -> bool:
    """Whether ``name`` (relative) is one wam_mic gives its files: the one to name last
    when saying which file of a folder is not wam_mic's."""
    return name.split("/")[0] in LEGACY_SWEEP_ENTRIES or _is_run_file(name)


def owned_files(folder: Path, kind: str) -> set[str] | None:
    """The files of ``folder`` that wam_mic wrote as a folder of ``kind`` (its manifest
    included), or ``None`` when the folder is not one of wam_mic's of that kind."""
    present = _files_under(folder)
    manifest = read_manifest(folder)
    if manifest is None:
        if MANIFEST in present:
            return None  # a manifest not of ours, or damaged: the folder is not ours
        if kind == "run" and _is_legacy_run(folder, present):
            return set(present)
        if kind == "sweep" and _is_legacy_sweep(folder):
            return set(present)
        return None
    if manifest.get("kind") != kind:
        return None
    if kind != "run":
        # A sweep's folder grows file by file, its manifest listing none. A sweep deletes
        # a variant's previous review files when the variant runs again (under
        # runs/<hash>/) and, in figures/, only those its previous sweep.json listed and
        # it did not draw again (wam_mic.sweeps.executor): a user's file there stays.
        return set(present)
    return {MANIFEST, *(manifest.get("files") or [])} & set(present)


def foreign_file(folder: Path, kind: str) -> str | None:
    """A file in ``folder`` that wam_mic did not write as a folder of ``kind``, or ``None``
    when the folder holds no file or only wam_mic's (see the module's docstring)."""
    present = _files_under(folder)
    if not present:
        return None
    owned = owned_files(folder, kind)
    if owned is None:
        if read_manifest(folder) is not None:
            return MANIFEST  # of another kind of folder (:func:`_refuse_foreign` says which)
        others = [name for name in present if name != MANIFEST] or [MANIFEST]
        return next((name for name in others if not _is_ours_by_name(name)), others[0])
    return next((name for name in present if name not in owned), None)


def remove_owned(folder: Path, kind: str) -> list[str]:
    """Delete the files wam_mic wrote in ``folder`` (a folder of ``kind``) and the folders
    left empty, ``folder`` included; return what remains (relative paths), which is left
    where it is."""
    owned = {name for name in owned_files(folder, kind) or set() if not name.endswith("/")}
    for name in sorted(owned, key=lambda n: n == MANIFEST):  # the manifest last
        with contextlib.suppress(FileNotFoundError):
            (folder / name).unlink()
    # The folders that held what was removed, deepest first, if that left them empty; and
    # ``folder`` itself, also when it held nothing (the empty ``--out`` a run replaced).
    parents = {folder / parent for name in owned for parent in Path(name).parents} | {folder}
    for parent in sorted(parents, key=lambda p: -len(p.parts)):
        with contextlib.suppress(OSError):
            os.rmdir(parent)  # only if empty
    return _files_under(folder) if folder.exists() else []


_TEMPORARY = re.compile(r"(.*/)?\.[^/]+\.\d+\.tmp[^/]*|(.*/)?\.write-test")
"""A temporary file of :func:`wam_mic.storage.atomic_path`, or the writability probe."""


def _holds_only_a_run(folder: Path) -> bool:
    """Whether ``folder`` holds only a run's files: those its manifest lists, or (a run
    killed while it was written, without a manifest yet) the names a run writes and their
    temporary siblings."""
    if foreign_file(folder, "run") is None:
        return True
    if read_manifest(folder) is not None:
        return False
    return all(_TEMPORARY.fullmatch(name) or _is_run_file(name) for name in _files_under(folder))


def _refuse_foreign(folder: Path, kind: str, option: str) -> None:
    manifest = read_manifest(folder) if folder.is_dir() else None
    if manifest is not None and manifest.get("kind") != kind:
        raise InputError(
            f"{option}: {folder} is a {manifest.get('kind')} folder wam_mic wrote, not a "
            f"{kind} folder; choose another folder for the {kind}"
        )
    foreign = foreign_file(folder, kind)
    if foreign is not None:
        raise InputError(
            f"{option}: {folder} holds files wam_mic did not write ({foreign}); "
            "choose a new folder, or empty this one"
        )


def _check_not_cwd(out: Path, option: str) -> None:
    cwd = Path.cwd().resolve()
    if out == cwd or out in cwd.parents:
        raise InputError(
            f"{option}: {out} is the current folder or holds it; choose a folder of its own"
        )


def resolve_out(out: str | os.PathLike, option: str = "--out") -> Path:
    """``out`` as an absolute path, a symbolic link followed to its target.

    Raises:
        InputError: ``out`` is the current folder or one of its parents, the file
            system's root, a file, a loop of symbolic links, or a name the system refuses.
    """
    try:
        path = Path(os.path.realpath(os.fspath(out)))
        looped = os.path.islink(path)  # realpath leaves a loop of links as it found it
        if path.exists() and not path.is_dir():
            raise InputError(f"{option}: {out} exists and is not a folder")
        blocking = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
        if blocking is not None:
            raise InputError(f"{option}: {out}: {blocking} is a file, not a folder")
    except OSError as exc:  # a name too long, a component that is a file, ...
        raise InputError(f"{option}: {out}: {reason(exc)}") from None
    if looped:
        raise InputError(f"{option}: {out} is a symbolic link that leads back to itself")
    if path.parent == path:
        raise InputError(f"{option}: {out} is the file system's root")
    _check_not_cwd(path, option)
    return path


def claim_folder(path: str | os.PathLike, kind: str, option: str = "--out") -> Path:
    """Make ``path`` a folder of ``kind`` that wam_mic owns (created, its manifest written)
    and return its resolved path, or refuse it; nothing is written when it is refused.

    Raises:
        InputError: ``path`` is a file, or a folder holding files wam_mic did not write.
    """
    folder = resolve_out(path, option)  # absent or a folder
    if folder.is_dir():
        _refuse_foreign(folder, kind, option)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{option}: {folder}: cannot write there ({exc.strerror})") from None
    if read_manifest(folder) is None:
        write_manifest(folder, kind, [])
    return folder


@contextlib.contextmanager
def folder_lock(
    folder: Path, option: str = "--out", shown: str | os.PathLike | None = None
) -> Iterator[None]:
    """Hold the exclusive lock of ``folder`` (``flock`` on its hidden sibling
    ``.NAME.lock``, which :class:`OutputFolder` takes too) for the block: a run and a sweep,
    or two sweeps, never write one folder at once. The kernel releases it if the process dies.

    The sibling exists only while the lock is held: it is removed, still locked, on the way
    out (a process that opened it before then finds, once it holds the lock, that the name
    is gone or another file, and locks the new one instead). The folders created to hold
    it are removed too when ``folder`` was not made in the block: a refused run leaves
    nothing. A killed process leaves the sibling, which the next one takes and removes.

    Raises:
        InputError: another process holds it, or the sibling cannot be created (the
            message names ``shown``, ``folder`` by default).
    """
    shown = folder if shown is None else shown
    lock = folder.parent / f".{folder.name}.lock"
    created = [p for p in (folder.parent, *folder.parent.parents) if not p.exists()]
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                raise InputError(f"{option}: {shown} is being written by another run") from None
            held = os.fstat(fd)
            try:
                named = os.stat(lock)
            except FileNotFoundError:
                named = None
            if named is not None and (named.st_dev, named.st_ino) == (held.st_dev, held.st_ino):
                break
            os.close(fd)  # its holder removed it after we opened it: take the new one
    except InputError:
        _remove_empty(created)
        raise
    except OSError as exc:
        _remove_empty(created)
        raise InputError(f"{option}: {shown}: cannot write there ({exc.strerror})") from None
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)  # while it is held: no other process holds this file
        os.close(fd)  # closing the descriptor releases the lock
        if not folder.exists():
            _remove_empty(created)


def _remove_empty(folders: list[Path]) -> None:
    """Remove each of ``folders`` (deepest first) that is empty; leave the others."""
    for path in folders:
        with contextlib.suppress(OSError):
            os.rmdir(path)


def exchange(a: Path, b: Path) -> bool:
    """Swap the two existing paths ``a`` and ``b`` atomically (Linux's
    ``renameat2(RENAME_EXCHANGE)``); return ``False`` where the platform or the file
    system cannot, having changed nothing.

    Raises:
        OSError: the call failed for another reason.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p]
    renameat2.argtypes += [ctypes.c_uint]
    renameat2.restype = ctypes.c_int
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), os.fspath(a))


class OutputFolder:
    """``with OutputFolder(out) as folder:`` write into ``folder.path``, then ``commit()``.

    Checks happen on entry, before any simulation: ``out`` must be absent, empty or a run
    folder wam_mic wrote (see the module's docstring); its parent must be creatable and
    writable, and no other process may be writing it. Leftovers of a killed run on the same
    ``out`` are recovered or removed on entry, and reported through ``say``.

    Raises:
        InputError: ``out`` is a file, holds files wam_mic did not write, is the current
            folder, cannot be created or written, or is locked by another run (the message
            names it).
    """

    KIND = "run"

    def __init__(self, out: str | os.PathLike, say: Say | None = None) -> None:
        self.requested = Path(out)
        self.out = resolve_out(out)
        self.path = self._sibling("partial", os.getpid())
        self._say = say or (lambda message: None)
        self._lock = contextlib.ExitStack()
        self._committed = False

    def _sibling(self, what: str, pid: int | str) -> Path:
        return self.out.parent / f".{self.out.name}.{what}-{pid}"

    def __enter__(self) -> OutputFolder:
        out = self.out  # resolve_out found it absent or a folder
        self._lock.enter_context(folder_lock(out, "--out", shown=self.requested))
        try:
            self._tidy_leftovers()
            if out.is_dir():
                _refuse_foreign(out, self.KIND, "--out")
            self.path.mkdir()
            probe = self.path / ".write-test"
            probe.write_bytes(b"")
            probe.unlink()
        except InputError:
            self._release()
            raise
        except OSError as exc:
            self._release()
            raise InputError(
                f"--out: {self.requested}: cannot write there ({exc.strerror})"
            ) from None
        return self

    def leftovers(self) -> list[Path]:
        """The ``.NAME.partial-PID`` and ``.NAME.old-PID`` siblings of ``out`` (PID digits
        only) that hold only what a run writes, newest first; a folder of that name holding
        anything else is not wam_mic's, and is reported and left alone."""
        found = []
        for what in ("partial", "old"):
            for p in self.out.parent.glob(f".{self.out.name}.{what}-*"):
                if not p.name.rpartition("-")[2].isdigit() or p.is_symlink() or not p.is_dir():
                    continue
                if _holds_only_a_run(p):
                    found.append(p)
                else:
                    self._say(f"left {p} alone: named like a killed run's, it holds other files")
        return sorted(found, key=lambda p: p.stat().st_mtime, reverse=True)

    def _tidy_leftovers(self) -> None:
        """Recover a killed commit's run when ``out`` is missing; remove the other
        leftovers (they hold only what wam_mic wrote, under names only it uses)."""
        leftovers = self.leftovers()
        if not self.out.exists():
            complete = [p for p in leftovers if read_manifest(p) is not None]
            complete += [
                p
                for p in leftovers
                if ".old-" in p.name and p not in complete and owned_files(p, self.KIND) is not None
            ]
            if complete:
                os.rename(complete[0], self.out)
                leftovers.remove(complete[0])
                self._say(
                    f"recovered {self.requested} from {complete[0].name}, left by a run "
                    "killed while it was being put in place"
                )
        for leftover in leftovers:
            if read_manifest(leftover) is not None:
                self._discard(leftover)  # a whole run: only what its manifest lists
            else:
                shutil.rmtree(leftover)  # a run killed while it was written: all wam_mic's
            self._say(f"removed {leftover.name}, left in {leftover.parent} by a killed run")

    def _discard(self, previous: Path) -> None:
        """Remove a previous run's files; keep anything else, visibly, beside ``out``."""
        remaining = remove_owned(previous, self.KIND)
        if remaining:
            kept = self.out.parent / f"{self.out.name}.kept-{os.getpid()}"
            os.rename(previous, kept)
            self._say(
                f"kept {kept}: {len(remaining)} file(s) that wam_mic did not write were "
                f"added to {self.requested} during the run ({remaining[0]})"
            )

    def commit(self) -> Path:
        """Put the written folder in place of ``out``, whole (see the module's docstring);
        return ``out``. Its manifest is written last, listing every file written."""
        write_manifest(self.path, self.KIND, [f for f in _files_under(self.path) if f != MANIFEST])
        try:
            if self.out.exists():
                os.chmod(self.path, stat.S_IMODE(self.out.stat().st_mode))  # as it was
                if exchange(self.path, self.out):
                    self._committed = True
                    self._discard(self.path)  # now the previous run
                else:
                    old = self._sibling("old", os.getpid())
                    os.replace(self.out, old)
                    os.replace(self.path, self.out)
                    self._committed = True
                    self._discard(old)
            else:
                os.rename(self.path, self.out)
        except OSError as exc:
            if self._committed:  # in place; only the previous run's removal failed
                raise StorageError(
                    exc.errno or 0,
                    f"{reason(exc)} removing the previous run beside {self.requested}",
                ) from None
            self._committed = True  # keep the new run where it is: the next run recovers it
            raise StorageError(
                exc.errno or 0,
                f"{reason(exc)} putting the run in place at {self.requested}; "
                f"it is kept whole in {self.path}",
            ) from None
        self._committed = True
        return self.out

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if not self._committed:
            with contextlib.suppress(OSError):
                shutil.rmtree(self.path)
        self._release()
        if not self._committed and isinstance(exc, StorageError) and str(self.path) in str(exc):
            # Name the file as the user will look for it, not in the temporary folder.
            message = str(exc).replace(str(self.path), str(self.requested))
            raise StorageError(exc.errno or 0, message) from None

    def _release(self) -> None:
        self._lock.close()
