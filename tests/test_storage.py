"""wam_mic.storage: atomic files, and output folders that never replace what is not theirs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from wam_mic import cli
from wam_mic.errors import InputError, StorageError
from wam_mic.storage import (
    MANIFEST,
    OutputFolder,
    claim_folder,
    folder_lock,
    read_manifest,
    write_text,
)
from wam_mic.storage.files import atomic_path
from wam_mic.storage.folders import exchange


def _tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative path -> bytes)."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def _commit_run(out: Path, files: dict[str, str], say=None) -> Path:
    with OutputFolder(out, say=say) as folder:
        for name, text in files.items():
            write_text(folder.path / name, text)
        return folder.commit()


# -- atomic files -----------------------------------------------------------------------------


def test_a_failed_write_leaves_the_previous_file_and_no_temporary(tmp_path):
    path = tmp_path / "summary.json"
    write_text(path, "previous")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("the writer failed")
    assert path.read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_an_oserror_becomes_one_line_naming_the_file(tmp_path):
    with pytest.raises(StorageError) as caught, atomic_path(tmp_path / "recording.rrd") as tmp:
        raise OSError(28, os.strerror(28), str(tmp))
    message = str(caught.value)
    assert message == f"no space left on device writing {tmp_path / 'recording.rrd'}"
    assert "\n" not in message
    assert list(tmp_path.iterdir()) == []


def test_a_file_size_limit_in_a_real_process_is_one_line_and_exit_1(tmp_path):
    """RLIMIT_FSIZE with SIGXFSZ ignored: write() fails with EFBIG, as on a full disk."""
    script = textwrap.dedent(
        f"""
        import resource, signal, sys
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (1000, 1000))
        from wam_mic.errors import StorageError
        from wam_mic.storage import write_bytes
        try:
            write_bytes({str(tmp_path / "big.bin")!r}, b"x" * 100_000)
        except StorageError as exc:
            print(exc, file=sys.stderr)
            sys.exit(1)
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f"file too large (a file-size limit?) writing {tmp_path / 'big.bin'}"
    ]
    assert list(tmp_path.iterdir()) == []


# -- what --out may be ------------------------------------------------------------------------


def test_a_folder_holding_a_users_file_is_refused_and_kept(tmp_path):
    out = tmp_path / "mydata"
    out.mkdir()
    (out / "thesis.tex").write_text("x")
    with pytest.raises(InputError, match=r"mydata holds files wam_mic did not write \(thesis"):
        OutputFolder(out).__enter__()
    assert _tree(out) == {"thesis.tex": b"x"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mydata"]


def test_the_cli_refuses_it_before_simulating_with_exit_2(tmp_path, capsys, monkeypatch):
    out = tmp_path / "mydata"
    out.mkdir()
    (out / "thesis.tex").write_text("x")

    def never(*args, **kwargs):
        raise AssertionError("simulated a run whose --out is refused")

    monkeypatch.setattr("wam_mic.experiments.run", never)  # what the CLI calls
    code = cli.main(["run", "transport_unit_mass", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == cli.EXIT_BAD_INPUT
    assert len(err) == 1 and "thesis.tex" in err[0] and str(out) in err[0]
    assert _tree(out) == {"thesis.tex": b"x"}


def test_an_empty_folder_and_a_previous_run_are_replaced_whole(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    said: list[str] = []
    _commit_run(out, {"summary.json": "1", "scenario.toml": "a"}, say=said.append)
    manifest = read_manifest(out)
    assert manifest is not None and manifest["kind"] == "run"
    assert manifest["files"] == ["scenario.toml", "summary.json"]
    # The empty folder it replaced is gone, not left beside it as a killed run's leftover.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    _commit_run(out, {"summary.json": "2"}, say=said.append)
    assert said == []
    assert _tree(out).keys() == {MANIFEST, "summary.json"}
    assert (out / "summary.json").read_text() == "2"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_file_added_to_a_run_folder_makes_it_not_wam_mics(tmp_path):
    out = tmp_path / "run"
    _commit_run(out, {"summary.json": "1"})
    (out / "notes.md").write_text("mine")
    with pytest.raises(InputError, match=r"notes\.md"):
        _commit_run(out, {"summary.json": "2"})
    assert (out / "notes.md").read_text() == "mine"
    assert (out / "summary.json").read_text() == "1"


def test_a_file_added_during_the_run_is_kept_beside_it(tmp_path):
    out = tmp_path / "run"
    _commit_run(out, {"summary.json": "1"})
    said: list[str] = []
    with OutputFolder(out, say=said.append) as folder:
        (out / "notes.md").write_text("written while it ran")
        write_text(folder.path / "summary.json", "2")
        folder.commit()
    assert (out / "summary.json").read_text() == "2"
    kept = [p for p in tmp_path.iterdir() if p.name.startswith("run.kept-")]
    assert len(kept) == 1 and _tree(kept[0]) == {"notes.md": b"written while it ran"}
    assert len(said) == 1 and "notes.md" in said[0] and str(kept[0]) in said[0]


def test_a_run_folder_from_before_manifests_is_recognised(tmp_path):
    out = tmp_path / "old_run"
    (out / "figures").mkdir(parents=True)
    for name in ("scenario.toml", "recording.rrd", "figures/fig3_positions_velocities.png"):
        (out / name).write_text(name)
    old_summary = json.dumps({"scenario": "transport", "seed": 0, "ticks": 12001})
    (out / "summary.json").write_text(old_summary)  # as runs before manifests wrote it
    _commit_run(out, {"summary.json": "new"})
    assert _tree(out).keys() == {MANIFEST, "summary.json"}
    legacy_looking = tmp_path / "not_a_run"
    legacy_looking.mkdir()
    (legacy_looking / "summary.json").write_text("{}")
    (legacy_looking / "data.csv").write_text("1,2")
    with pytest.raises(InputError, match=r"data\.csv"):
        OutputFolder(legacy_looking).__enter__()


@pytest.mark.parametrize(
    ("summary", "figure"),
    [
        ('{"my": "precious"}', "fig3_positions_velocities.png"),  # not a run's summary
        ("not json", "fig3_positions_velocities.png"),
        ('{"scenario": "transport", "ticks": 12001}', "my_plot.png"),  # no figure of a run's
    ],
)
def test_a_users_folder_named_like_an_old_run_is_refused_and_kept(tmp_path, summary, figure):
    out = tmp_path / "results"
    (out / "figures").mkdir(parents=True)
    (out / "summary.json").write_text(summary)
    (out / "scenario.toml").write_text("notes")
    (out / "figures" / figure).write_bytes(b"\x89PNG mine")
    before = _tree(out)
    with pytest.raises(InputError, match="holds files wam_mic did not write"):
        _commit_run(out, {"summary.json": "new"})
    assert _tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]


def test_a_sweep_folder_is_not_a_run_folder(tmp_path):
    sweep = claim_folder(tmp_path / "sweep", "sweep")
    assert read_manifest(sweep)["kind"] == "sweep"
    assert claim_folder(tmp_path / "sweep", "sweep") == sweep  # claimed again: its own
    with pytest.raises(InputError, match="is a sweep folder wam_mic wrote, not a run folder"):
        OutputFolder(sweep).__enter__()
    run = _commit_run(tmp_path / "run", {"summary.json": "1"})
    with pytest.raises(InputError, match="is a run folder wam_mic wrote, not a sweep folder"):
        claim_folder(run, "sweep")
    user = tmp_path / "user"
    user.mkdir()
    (user / "a.txt").write_text("a")
    with pytest.raises(InputError, match=r"a\.txt"):
        claim_folder(user, "sweep")
    assert _tree(user) == {"a.txt": b"a"}


def test_a_sweep_folder_from_before_manifests_is_recognised(tmp_path):
    old = tmp_path / "old_sweep"
    (old / "runs" / "0123456789abcdef").mkdir(parents=True)
    (old / "sweep.json").write_text("{}")
    (old / "results.csv").write_text("variant\n0\n")
    claim_folder(old, "sweep")
    assert read_manifest(old)["kind"] == "sweep"
    assert (old / "results.csv").read_text() == "variant\n0\n"
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    (mixed / "sweep.json").write_text("{}")
    (mixed / "thesis.tex").write_text("x")
    with pytest.raises(InputError, match=r"thesis\.tex"):
        claim_folder(mixed, "sweep")


def test_the_current_folder_and_its_parents_are_refused(tmp_path, monkeypatch):
    inner = tmp_path / "a" / "b"
    inner.mkdir(parents=True)
    monkeypatch.chdir(inner)
    for out in (".", "..", str(tmp_path)):
        with pytest.raises(InputError, match="the current folder or holds it"):
            OutputFolder(out)


def test_a_symlinked_out_is_written_through_and_stays_a_link(tmp_path):
    target = tmp_path / "target"
    link = tmp_path / "link"
    link.symlink_to(target)  # dangling until the first run
    _commit_run(link, {"summary.json": "1"})
    _commit_run(link, {"summary.json": "2"})
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert (target / "summary.json").read_text() == "2"
    assert not any(".old" in p.name or ".partial" in p.name for p in tmp_path.iterdir())


# -- the commit -------------------------------------------------------------------------------


def test_exchange_swaps_two_folders(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "x").write_text("a")
    (b / "x").write_text("b")
    swapped = exchange(a, b)
    if sys.platform != "linux":  # renameat2 is Linux's; elsewhere the two-rename commit
        assert not swapped and (a / "x").read_text() == "a"
        return
    assert swapped
    assert (a / "x").read_text() == "b" and (b / "x").read_text() == "a"


def _killed_while_committing(tmp_path: Path, where: str) -> subprocess.CompletedProcess:
    """A child commits a second run into ``out`` and SIGKILLs itself at ``where``."""
    script = textwrap.dedent(
        f"""
        import os, signal
        from wam_mic.storage import OutputFolder, write_text
        from wam_mic.storage import folders

        def die(*args, **kwargs):
            os.kill(os.getpid(), signal.SIGKILL)

        out = {str(tmp_path / "out")!r}
        with OutputFolder(out) as folder:
            write_text(folder.path / "summary.json", "1")
            folder.commit()
        if {where!r} == "after_exchange":
            folders.OutputFolder._discard = die
        else:  # the two renames where exchange is refused: killed between them
            folders.exchange = lambda a, b: False
            real = os.replace
            calls = []
            def replace(src, dst):
                if os.path.isdir(src):  # the folders' renames, not their files'
                    calls.append(src)
                if len(calls) == 2:
                    die()
                real(src, dst)
            folders.os.replace = replace
        with OutputFolder(out) as folder:
            write_text(folder.path / "summary.json", "2")
            folder.commit()
        """
    )
    return subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)


def test_a_kill_after_the_exchange_leaves_the_new_run_whole(tmp_path):
    done = _killed_while_committing(tmp_path, "after_exchange")
    assert done.returncode == -signal.SIGKILL
    out = tmp_path / "out"
    assert (out / "summary.json").read_text() == "2"  # never a moment without a run
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".out.partial-")]
    assert len(leftovers) == 1
    said: list[str] = []
    _commit_run(out, {"summary.json": "3"}, say=said.append)
    assert said == [f"removed {leftovers[0]}, left in {tmp_path} by a killed run"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_kill_between_two_renames_is_recovered_by_the_next_run(tmp_path):
    done = _killed_while_committing(tmp_path, "between_renames")
    assert done.returncode == -signal.SIGKILL
    out = tmp_path / "out"
    assert not out.exists()
    old = [p for p in tmp_path.iterdir() if p.name.startswith(".out.old-")]
    new = [p for p in tmp_path.iterdir() if p.name.startswith(".out.partial-")]
    assert len(old) == 1 and (old[0] / "summary.json").read_text() == "1"
    assert len(new) == 1 and (new[0] / "summary.json").read_text() == "2"
    said: list[str] = []
    with OutputFolder(out, say=said.append) as folder:
        # Recovered on entry, before this run writes anything: the newest whole run (its
        # manifest is written last, so a folder holding one is complete).
        assert (out / "summary.json").read_text() == "2"
        assert json.loads((out / MANIFEST).read_text())["files"] == ["summary.json"]
        write_text(folder.path / "summary.json", "3")
        folder.commit()
    assert said == [
        f"recovered {out} from {new[0].name}, left by a run killed while it was being put in place",
        f"removed {old[0].name}, left in {tmp_path} by a killed run",
    ]
    assert (out / "summary.json").read_text() == "3"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_run_that_fails_leaves_the_previous_run_and_no_leftover(tmp_path):
    out = tmp_path / "out"
    _commit_run(out, {"summary.json": "1"})
    before = _tree(out)
    with pytest.raises(RuntimeError), OutputFolder(out) as folder:
        write_text(folder.path / "summary.json", "2")
        raise RuntimeError("the simulation failed")
    assert _tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_second_writer_is_refused_while_the_first_writes(tmp_path):
    out = tmp_path / "out"
    with OutputFolder(out):
        with pytest.raises(InputError, match="being written by another run"):
            OutputFolder(out).__enter__()


# -- what a QA probe found: folders that look like wam_mic's but are not -----------------------


def _held(path: Path) -> bool:
    """Whether another open file holds the flock of the file now at ``path``."""
    import fcntl

    fd = os.open(path, os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)
    return False


def test_the_lock_exists_only_while_held_and_a_refusal_leaves_no_folder(tmp_path):
    out = tmp_path / "new" / "deeper" / "out"
    lock = out.parent / ".out.lock"
    with folder_lock(out):
        assert _held(lock)
    assert not tmp_path.joinpath("new").exists()  # nothing made, nothing left
    with folder_lock(out):
        out.mkdir()
    assert sorted(p.name for p in out.parent.iterdir()) == ["out"]


def test_a_lock_file_removed_by_its_holder_is_not_the_one_taken(tmp_path, monkeypatch):
    """A process that opened ``.NAME.lock`` just before its holder removed it and another
    process made a new one locks that new file, not the removed one."""
    import fcntl

    from wam_mic.storage import folders

    out = tmp_path / "out"
    lock = tmp_path / ".out.lock"
    real, calls = fcntl.flock, []

    def after_a_release(fd, operation):
        if not calls:  # between our open and flock: the holder released and removed it,
            lock.unlink()  # and a newcomer made its own
            os.close(os.open(lock, os.O_RDWR | os.O_CREAT))
        calls.append(fd)
        return real(fd, operation)

    monkeypatch.setattr(folders.fcntl, "flock", after_a_release)
    with folder_lock(out):
        assert len(calls) == 2 and _held(lock)  # the file at the name is the one held
    assert not lock.exists()


def test_a_users_folders_named_like_leftovers_are_left_alone(tmp_path):
    backup = tmp_path / ".mydata.old-backup"  # not a PID: not wam_mic's name
    backup.mkdir()
    (backup / "chapter1.tex").write_text("my only copy")
    notes = tmp_path / ".mydata.partial-12345"  # wam_mic's name, but not a run's files
    notes.mkdir()
    (notes / "todo.txt").write_text("mine")
    said: list[str] = []
    _commit_run(tmp_path / "mydata", {"summary.json": "1"}, say=said.append)
    assert (backup / "chapter1.tex").read_text() == "my only copy"
    assert (notes / "todo.txt").read_text() == "mine"
    assert said == [f"left {notes} alone: named like a killed run's, it holds other files"]


def test_a_killed_runs_partial_folder_without_a_manifest_is_removed(tmp_path):
    partial = tmp_path / ".out.partial-999999"
    (partial / "figures").mkdir(parents=True)
    (partial / "summary.json").write_text("{}")
    (partial / "figures" / ".fig3.999999.tmp.png").write_bytes(b"half")
    said: list[str] = []
    _commit_run(tmp_path / "out", {"summary.json": "1"}, say=said.append)
    assert not partial.exists()
    assert said == [f"removed {partial.name}, left in {tmp_path} by a killed run"]


def test_empty_folders_of_the_user_are_files_to_keep(tmp_path):
    out = tmp_path / "e9"
    (out / "my_empty_project" / "src").mkdir(parents=True)
    with pytest.raises(InputError, match=r"my_empty_project/src/"):
        OutputFolder(out).__enter__()
    assert (out / "my_empty_project" / "src").is_dir()


def test_a_rerun_keeps_the_folders_mode(tmp_path):
    out = tmp_path / "private"
    _commit_run(out, {"summary.json": "1"})
    out.chmod(0o700)
    _commit_run(out, {"summary.json": "2"})
    assert (out.stat().st_mode & 0o777) == 0o700


def test_a_loop_of_links_and_a_name_too_long_are_refused_in_one_line(tmp_path):
    (tmp_path / "loop1").symlink_to(tmp_path / "loop2")
    (tmp_path / "loop2").symlink_to(tmp_path / "loop1")
    with pytest.raises(InputError, match="leads back to itself"):
        OutputFolder(tmp_path / "loop1")
    deep = "/".join(["d" * 200] * 25)  # past PATH_MAX
    with pytest.raises(InputError, match="file name too long"):
        OutputFolder(tmp_path / deep)
    (tmp_path / "afile").write_text("x")
    with pytest.raises(InputError, match=r"afile is a file, not a folder"):
        OutputFolder(tmp_path / "afile" / "sub")


def test_a_commit_the_system_refuses_names_out_and_keeps_the_new_run(tmp_path, monkeypatch):
    out = tmp_path / "out"
    _commit_run(out, {"summary.json": "1"})
    from wam_mic.storage import folders

    def refused(a, b):
        raise OSError(1, os.strerror(1), str(a))

    monkeypatch.setattr(folders, "exchange", refused)
    with pytest.raises(StorageError) as caught, OutputFolder(out) as folder:
        write_text(folder.path / "summary.json", "2")
        folder.commit()
    message = str(caught.value)
    assert message.startswith(f"operation not permitted putting the run in place at {out}")
    assert (out / "summary.json").read_text() == "1"  # the previous run, whole
    (kept,) = tmp_path.glob(".out.partial-*")
    assert str(kept) in message and (kept / "summary.json").read_text() == "2"
