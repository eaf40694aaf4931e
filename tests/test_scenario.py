"""Scenario files: every bundled one loads, bad keys and values are one-line errors."""

import pytest

from wam_mic import InputError
from wam_mic.assets import bundled_dir
from wam_mic.experiments import bundled_scenarios, load_scenario


def test_every_bundled_scenario_loads(repo_root):
    assert bundled_dir("scenarios") == repo_root / "scenarios"  # a source checkout's
    names = bundled_scenarios()
    assert "transport" in names
    for name, description in names.items():
        scenario = load_scenario(name)
        assert scenario.name == name
        assert description and not description.startswith("(invalid")
        for path in scenario.demonstration_paths():
            assert path.is_file(), path


def test_transport_writes_out_the_papers_defaults():
    p = load_scenario("transport").policy
    assert (p.lambda_R, p.lambda_E, p.length_scale, p.signal_variance, p.noise_variance) == (
        0.1,
        1e-4,
        0.1,
        0.1,
        1e-3,
    )


def test_the_human_table_takes_a_stiffness_or_rigid(tmp_path):
    path = tmp_path / "human.toml"
    path.write_text("[human]\nstiffness = 500\ndamping = 20.0\nmass = 2.0\n")
    impedance = load_scenario(path).human.impedance()
    assert (impedance.stiffness, impedance.damping, impedance.mass) == (500.0, 20.0, 2.0)
    path.write_text("[human]\nstiffness = 'rigid'\n")
    assert load_scenario(path).human.impedance() is None
    # The resolved scenario writes it back as it was read.
    assert 'stiffness = "rigid"' in load_scenario(path).to_toml(tmp_path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("bogus = 1", "unknown key 'bogus'; valid keys are name, description, seed"),
        ("[plant]\nkind = 'robot'", "plant.kind: 'robot' is not one of 'pointmass', 'arm', 'wam'"),
        (
            "[plant]\nkind = 'arm'\nrobot = 'kuka'",
            "plant.robot: unknown robot 'kuka'; known: 'wam'",
        ),
        (
            "[plant]\nkind = 'wam'\nrobot = 'panda'",
            "plant.kind: 'wam' is the arm 'wam', not robot = 'panda'",
        ),
        ("[plant]\nmass = 1.0", "plant: unknown key 'mass'; valid keys are kind, robot, dt"),
        ("[policy]\nlambda_R = -1.0", "policy.lambda_R: must be > 0"),
        ("[policy]\nlambda_R = 'big'", "policy.lambda_R: expected a number"),
        ("seed = 1.5", "seed: expected an integer"),
        (
            "[[perturbations]]\nforce = [1, 2, 3]",
            r"perturbations\[0\]: missing required key 'start'",
        ),
        ("[[perturbations]]\nstart = 1.0\nforce = [1, 2]", r"force: expected 3 values, got 2"),
        ("[demonstrations]\nfiles = []", "demonstrations.files: needs at least one file"),
        ("[uncertainty]\ndirection = [0, 0, 0]", "uncertainty.direction: must not be the zero"),
        ("x = [", "not valid TOML"),
        ("[human]\nstiffness = 'soft'", "human.stiffness: expected a number or 'rigid'"),
        ("[human]\nstiffness = -300.0", "human.stiffness: must be a finite number > 0"),
        ("[human]\ndamping = -1.0", "human.damping: must be a finite number >= 0"),
        ("[human]\nmass = 0.0", "human.mass: must be a finite number > 0"),
        (
            "[human]\nmass = 1e-5",
            r"human.stiffness, human.mass: sqrt\(stiffness / mass\) = sqrt\(.* / 1e-05\) = "
            r".* too fast",
        ),
        (
            "[human]\nstiffness = 1e9",
            r"human.stiffness, human.mass: sqrt\(stiffness / mass\) = sqrt\(1e\+09 / 1.5\)",
        ),
        ("[human]\narm = 1", "human: unknown key 'arm'; valid keys are stiffness, damping"),
        ("[hand]\nkind = 'hold'\nramp = 2.0", r"hand.ramp: must be in \[0, hold_duration\)"),
    ],
)
def test_bad_scenarios_are_one_line_errors_naming_the_file_and_key(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n")
    with pytest.raises(InputError, match=message) as excinfo:
        load_scenario(path)
    assert str(path) in str(excinfo.value)
    assert "\n" not in str(excinfo.value)


def test_unknown_scenario_name_lists_the_bundled_ones():
    with pytest.raises(InputError, match=r"no such scenario; bundled ones are .*transport"):
        load_scenario("no_such_scenario")


def test_a_folder_named_like_a_scenario_does_not_hide_it(tmp_path, monkeypatch):
    """``cd runs && wam-mic run transport``: ``runs/transport`` is the last run's output."""
    (tmp_path / "transport_unit_mass").mkdir()
    monkeypatch.chdir(tmp_path)
    assert load_scenario("transport_unit_mass").name == "transport_unit_mass"
