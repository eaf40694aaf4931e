"""The demonstration format, its loader's errors, and the seeded synthetic demonstration."""

import warnings

import numpy as np
import pytest

from wam_mic import InputError
from wam_mic.demos import (
    DEMONSTRATED_POINT,
    Demonstration,
    bag_carrying_demonstration,
    load_demonstration,
)
from wam_mic.demos.format import CSV_COLUMNS


def test_npz_round_trip(tmp_path):
    demo = bag_carrying_demonstration(seed=3)
    loaded = load_demonstration(demo.save(tmp_path / "demo.npz"))
    for name in ("time", "hand", "x", "xd"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(demo, name))
    assert loaded.meta == demo.meta
    assert not list(tmp_path.glob("*.tmp*"))


def test_csv_import(tmp_path):
    demo = bag_carrying_demonstration(seed=1)
    table = np.hstack([demo.time[:, None], demo.hand, demo.x, demo.xd])
    path = tmp_path / "demo.csv"
    np.savetxt(path, table, delimiter=",", header=",".join(CSV_COLUMNS), comments="")
    loaded = load_demonstration(path)
    np.testing.assert_allclose(loaded.x, demo.x, rtol=1e-15, atol=1e-17)


def test_a_csv_of_a_header_alone_says_it_has_no_sample(tmp_path):
    path = tmp_path / "empty.csv"
    path.write_text(",".join(CSV_COLUMNS) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # not NumPy's "input contained no data" first
        with pytest.raises(InputError, match=r"empty\.csv: no sample after the header; a "):
            load_demonstration(path)


def test_a_bundled_demonstration_loads_by_name_from_any_folder(tmp_path, monkeypatch, repo_root):
    monkeypatch.chdir(tmp_path)
    loaded = load_demonstration("bundled:data/transport_demo_0.npz")
    on_disk = load_demonstration(repo_root / "scenarios" / "data" / "transport_demo_0.npz")
    np.testing.assert_array_equal(loaded.hand, on_disk.hand)
    with pytest.raises(InputError, match=r"^bundled:data/nothing\.npz: no such demonstration"):
        load_demonstration("bundled:data/nothing.npz")


def test_synthetic_demonstration_is_the_papers_task():
    demo = bag_carrying_demonstration(seed=0)
    assert demo.duration == pytest.approx(8.0)
    assert np.allclose(np.diff(demo.time), 0.01)
    # The hand is translated onto the point at one sample: exact up to the rounding of
    # (a + (p - a)), a few ulps of 1 m.
    assert np.min(np.linalg.norm(demo.hand - DEMONSTRATED_POINT, axis=1)) <= 1e-15
    speed = np.abs(demo.xd)
    # The lift is along x3 and comes first; the carry is along x2 and comes second.
    t_lift = demo.time[np.argmax(speed[:, 2])]
    t_carry = demo.time[np.argmax(speed[:, 1])]
    assert 1.0 < t_lift < 2.0 and 5.0 < t_carry < 6.0
    assert demo.x[-1, 2] - demo.x[0, 2] > 0.2 and demo.x[-1, 1] - demo.x[0, 1] > 0.5
    # The velocities are the derivative of the positions.
    np.testing.assert_allclose(demo.xd, np.gradient(demo.x, demo.time, axis=0))


def test_synthetic_demonstration_is_reproducible_and_varies_with_the_seed():
    a, b, c = (bag_carrying_demonstration(seed=s) for s in (4, 4, 5))
    np.testing.assert_array_equal(a.hand, b.hand)
    assert np.max(np.abs(a.hand - c.hand)) > 1e-3


def test_bundled_demonstration_regenerates_from_its_seed(repo_root):
    """The bundled file was written on another machine: numpy's vectorised sin and exp round
    differently on other CPUs (measured: 2.2e-16 m in hand and x between AVX2 and AVX-512
    kernels, 1.1e-14 m/s in the finite-difference xd, which divides by 2 dt = 0.02 s). Within
    one machine the generator is bit-for-bit (the test above); across machines 1e-12 m and
    1e-10 m/s absolute: far above rounding, far below anything a tracking error could show."""
    bundled = load_demonstration(repo_root / "scenarios" / "data" / "synthetic_transport.npz")
    fresh = bag_carrying_demonstration(seed=0)
    np.testing.assert_array_equal(bundled.time, fresh.time)  # arange / rate: exact everywhere
    for name in ("hand", "x"):
        np.testing.assert_allclose(getattr(bundled, name), getattr(fresh, name), rtol=0, atol=1e-12)
    np.testing.assert_allclose(bundled.xd, fresh.xd, rtol=0, atol=1e-10)


def test_bad_files_name_the_file_and_field(tmp_path):
    with pytest.raises(InputError, match="no such demonstration file"):
        load_demonstration(tmp_path / "missing.npz")
    demo = bag_carrying_demonstration(seed=0)
    np.savez(tmp_path / "partial.npz", time=demo.time, hand=demo.hand)
    with pytest.raises(InputError, match=r"partial.npz: missing array\(s\) x, xd"):
        load_demonstration(tmp_path / "partial.npz")
    hand = demo.hand.copy()
    hand[10, 1] = np.nan
    np.savez(tmp_path / "nan.npz", time=demo.time, hand=hand, x=demo.x, xd=demo.xd)
    with pytest.raises(InputError, match=r"nan\.npz: hand: contains 1 NaN"):
        load_demonstration(tmp_path / "nan.npz")
    np.savez(tmp_path / "short.npz", time=demo.time, hand=demo.hand, x=demo.x[:-1], xd=demo.xd)
    with pytest.raises(InputError, match=r"short.npz: x: expected shape \(801, 3\)"):
        load_demonstration(tmp_path / "short.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match=r"junk\.npz: not a readable NPZ"):
        load_demonstration(tmp_path / "junk.npz")
    whole = demo.save(tmp_path / "whole.npz").read_bytes()
    for name, content in (("empty", b""), ("truncated", whole[: len(whole) // 2])):
        (tmp_path / f"{name}.npz").write_bytes(content)
        with pytest.raises(InputError, match=rf"{name}\.npz: not a readable NPZ"):
            load_demonstration(tmp_path / f"{name}.npz")
    (tmp_path / "bad.csv").write_text("t,a,b\n1,2,3\n")
    with pytest.raises(InputError, match=r"bad\.csv: header must be"):
        load_demonstration(tmp_path / "bad.csv")
    with pytest.raises(InputError, match="time: must be strictly increasing"):
        Demonstration(time=demo.time[::-1], hand=demo.hand, x=demo.x, xd=demo.xd)


def test_the_cli_writes_the_synthetic_demonstration_of_its_seed_and_rate(tmp_path, capsys):
    from wam_mic.cli import main
    from wam_mic.demos.format import load_demonstration
    from wam_mic.demos.synthetic import bag_carrying_demonstration

    out = tmp_path / "demo.npz"
    assert main(["demos", "synthetic", str(out), "--seed", "3", "--rate", "50"]) == 0
    assert "wrote" in capsys.readouterr().out
    written, expected = load_demonstration(out), bag_carrying_demonstration(3, 50.0)
    for name in ("time", "hand", "x", "xd"):
        np.testing.assert_array_equal(getattr(written, name), getattr(expected, name))
    assert main(["demos", "synthetic", str(out), "--rate", "-1"]) == 2


def test_the_cli_never_overwrites_a_file_without_force_and_writes_the_format_its_suffix_names(
    tmp_path, capsys
):
    from wam_mic.cli import main

    mine = tmp_path / "mine.npz"
    mine.write_bytes(b"mine")
    assert main(["demos", "synthetic", str(mine)]) == 2
    assert capsys.readouterr().err == f"wam-mic: error: {mine}: exists; --force overwrites it\n"
    assert mine.read_bytes() == b"mine"
    assert main(["demos", "synthetic", str(mine), "--force"]) == 0
    assert load_demonstration(mine).meta.startswith("wam_mic.demos.synthetic")

    # A suffix other than .npz or .csv is refused, the file left as it was: no NPZ bytes
    # put into a file whose name says another format.
    for name in ("notes", "notes.txt"):
        (tmp_path / name).write_text("hi\n")
        assert main(["demos", "synthetic", str(tmp_path / name), "--force"]) == 2
        assert "OUT must end in .npz or .csv" in capsys.readouterr().err
        assert (tmp_path / name).read_text() == "hi\n"
    # A folder, or a path under a file, is refused before anything is written.
    (tmp_path / "folder.npz").mkdir()
    assert main(["demos", "synthetic", str(tmp_path / "folder.npz"), "--force"]) == 2
    assert "is a folder; OUT names the file to write" in capsys.readouterr().err
    assert main(["demos", "synthetic", str(tmp_path / "notes" / "d.npz")]) == 2
    assert f"{tmp_path / 'notes'} is a file, not a folder" in capsys.readouterr().err

    # .csv writes the CSV the loader reads back, the same float64 values.
    out = tmp_path / "demo.CSV"
    assert main(["demos", "synthetic", str(out), "--seed", "3", "--rate", "50"]) == 0
    assert out.read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    written, expected = load_demonstration(out), bag_carrying_demonstration(3, 50.0)
    for name in ("time", "hand", "x", "xd"):
        np.testing.assert_array_equal(getattr(written, name), getattr(expected, name))
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "demo.CSV",
        "folder.npz",
        "mine.npz",
        "notes",
        "notes.txt",
    ]


def test_the_cli_refuses_a_rate_outside_two_to_max_samples_samples(tmp_path, capsys):
    from wam_mic.cli import main
    from wam_mic.demos.format import MAX_SAMPLES
    from wam_mic.demos.synthetic import rate_bounds

    low, high = rate_bounds()
    assert (low, high) == (0.125, 249_999.875)  # as `demos synthetic --help` gives them
    out = tmp_path / "demo.npz"
    # 1e-9 Hz gave no sample (an IndexError traceback), 1e9 Hz asked for 59.6 GiB.
    for rate in ("1e-9", "0.1249", "250000", "1e9", "nan", "inf", "0", "-1"):
        assert main(["demos", "synthetic", str(out), "--rate", rate]) == 2
        err = capsys.readouterr().err
        assert err.startswith("wam-mic: error: --rate: ") and err.count("\n") == 1, err
        if rate not in ("nan", "inf"):
            assert "from 0.125 to 249999.875 Hz" in err and "MAX_SAMPLES" in err
    assert not out.exists()
    assert main(["demos", "synthetic", str(out), "--rate", str(low)]) == 0
    assert len(load_demonstration(out)) == 2
    assert len(bag_carrying_demonstration(0, high).time) == MAX_SAMPLES
    with pytest.raises(InputError, match=r"^rate: must be from"):
        bag_carrying_demonstration(0, high * (1 + 1e-12))


class _Recorder:
    """A stand-in for :func:`wam_mic.sim.teaching.record_demonstration`: each demonstration
    the synthetic one of its seed. ``seeds``: those recorded, in order; ``stop = (n,
    exception)`` raises ``exception`` instead of the n-th recording (0-based)."""

    def __init__(self) -> None:
        self.seeds: list[int] = []
        self.stop: tuple[int, BaseException] | None = None

    def __call__(self, seed, *, scene):
        if self.stop is not None and len(self.seeds) == self.stop[0]:
            raise self.stop[1]
        self.seeds.append(seed)
        return bag_carrying_demonstration(seed)


@pytest.fixture
def recorded(monkeypatch):
    """``demos record`` without MuJoCo: the scene a stand-in, the recordings a
    :class:`_Recorder`'s."""
    import wam_mic.sim.scene
    import wam_mic.sim.teaching

    recorder = _Recorder()
    monkeypatch.setattr(wam_mic.sim.scene, "build_scene", lambda config: object())
    monkeypatch.setattr(wam_mic.sim.teaching, "record_demonstration", recorder)
    return recorder


def test_demos_record_checks_every_seed_before_recording_any(tmp_path, capsys, recorded):
    from wam_mic.cli import main

    # Before, seed 3 was recorded and -5 then failed with a ValueError traceback, exit 1.
    assert main(["demos", "record", "--out", str(tmp_path / "d"), "--seeds", "3", "-5"]) == 2
    assert capsys.readouterr().err == (
        "wam-mic: error: --seeds: must be an integer from 0 to 2**63 - 1, got -5\n"
    )
    assert recorded.seeds == [] and not (tmp_path / "d").exists()
    assert main(["demos", "record", "--out", str(tmp_path / "d"), "--seeds", "3", "4", "3"]) == 2
    assert capsys.readouterr().err == (
        "wam-mic: error: --seeds: 3 is given twice; each seed is one file\n"
    )
    assert recorded.seeds == [] and not (tmp_path / "d").exists()
    assert main(["demos", "record", "--out", str(tmp_path / "d"), "--seeds", "3", "4"]) == 0
    assert recorded.seeds == [3, 4]
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == [
        "transport_demo_3.npz",
        "transport_demo_4.npz",
    ]


def test_demos_record_refuses_paths_it_cannot_write_before_recording(tmp_path, capsys, recorded):
    """Before, a path under a file and a target that is a folder failed with exit 1 after
    the simulation, and ``--prefix ../escaped`` wrote beside ``--out``."""
    from wam_mic.cli import main

    (tmp_path / "file").write_text("mine\n")
    (tmp_path / "d" / "transport_demo_0.npz").mkdir(parents=True)
    cases = {
        ("--out", str(tmp_path / "file" / "sub")): f"{tmp_path / 'file'} is a file, not a folder",
        ("--out", str(tmp_path / "file")): f"--out: {tmp_path / 'file'} is not a folder",
        ("--out", str(tmp_path / "d"), "--force"): "is a folder; --force overwrites only files",
        ("--out", str(tmp_path / "d"), "--prefix", "../escaped"): "--prefix: '../escaped'",
        ("--out", str(tmp_path / "d"), "--prefix", "a/b"): "without a path separator",
        ("--out", str(tmp_path / "d"), "--prefix", ".."): "--prefix: '..' must be",
    }
    for options, message in cases.items():
        assert main(["demos", "record", "--seeds", "0", "1", *options]) == 2, options
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    assert recorded.seeds == []
    assert (tmp_path / "file").read_text() == "mine\n"
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == [
        "d",
        "d/transport_demo_0.npz",
        "file",
    ]


def test_an_interrupted_demos_record_says_which_files_it_wrote(tmp_path, capsys, recorded):
    """Before, SIGINT after three seeds said "interrupted before the simulation started;
    nothing written" beside the three files."""
    from wam_mic.cli import Terminated, main

    out = tmp_path / "d"
    seeds = ["--seeds", "0", "1", "2", "3", "4", "5", "6", "7"]
    recorded.stop = (3, KeyboardInterrupt())
    assert main(["demos", "record", "--out", str(out), *seeds]) == 130
    assert capsys.readouterr().err == (
        f"wam-mic: interrupted: 3 of 8 demonstrations recorded, each whole, in "
        f"{out / 'transport_demo_<seed>.npz'} (seeds 0 1 2); record the rest with "
        "--seeds 3 4 5 6 7\n"
    )
    assert sorted(p.name for p in out.iterdir()) == [f"transport_demo_{s}.npz" for s in range(3)]
    for seed in range(3):
        assert len(load_demonstration(out / f"transport_demo_{seed}.npz")) == 801

    recorded.seeds.clear()
    recorded.stop = (1, Terminated())
    assert main(["demos", "record", "--out", str(out), "--seeds", "3", "4"]) == 143
    assert "wam-mic: terminated: 1 of 2 demonstrations recorded" in capsys.readouterr().err

    recorded.seeds.clear()
    recorded.stop = (0, KeyboardInterrupt())
    assert main(["demos", "record", "--out", str(tmp_path / "e"), "--seeds", "0"]) == 130
    assert capsys.readouterr().err == (
        "wam-mic: interrupted; no demonstration recorded; nothing written\n"
    )
    assert not (tmp_path / "e").exists()


def test_docs_cli_md_documents_every_option_of_demos_record_and_synthetic(repo_root):
    """Each option, with the metavar ``--help`` gives it, is a row of the Demonstrations
    section's tables and is in the command's line of the command table."""
    import argparse

    from wam_mic.cli import _parser

    def subcommands(parser):
        (action,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        return action.choices

    text = (repo_root / "docs" / "cli.md").read_text()
    section = text[text.index("\n## Demonstrations\n") :]
    for name, parser in subcommands(subcommands(_parser())["demos"]).items():
        (usage,) = (
            line for line in text.splitlines() if line.startswith(f"| `wam-mic demos {name} ")
        )
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            token = action.option_strings[0] if action.option_strings else action.metavar
            if action.option_strings and action.nargs != 0:
                token += f" {action.metavar}"
            assert f"\n| `{token}" in section, (name, token)
            assert token in usage, (name, token)
