"""Each default hyperparameter has one home; the others read it. The values are the paper's
(Sec. IV-A, IV-D)."""

import dataclasses
import inspect

import numpy as np
import pytest

from wam_mic import InputError
from wam_mic.experiments.scenario import (
    HumanConfig,
    PerturbationConfig,
    PolicyConfig,
    Scenario,
    SensorConfig,
    load_scenario,
)
from wam_mic.learning import GaussianProcess
from wam_mic.policy import GMRParameters, GMRPolicy, UncertaintyAwareParameters
from wam_mic.safety import SafetyConfig
from wam_mic.sensing.tracker import Tracker
from wam_mic.sim.hand import HandImpedance
from wam_mic.sim.playback import ForcePulse

PAPER = {
    "lambda_R": 0.1,
    "lambda_E": 1e-4,
    "length_scale": 0.1,
    "signal_variance": 0.1,
    "noise_variance": 1e-3,
}


def _defaults(cls) -> dict:
    return {f.name: f.default for f in dataclasses.fields(cls)}


def test_the_policy_and_the_gp_default_to_the_papers_values():
    gp = UncertaintyAwareParameters()
    assert {name: getattr(gp, name) for name in PAPER} == PAPER
    assert gp.gp_method == "exact"
    signature = inspect.signature(GaussianProcess).parameters
    for name in ("length_scale", "signal_variance", "noise_variance"):
        assert signature[name].default == PAPER[name]
    assert signature["method"].default == gp.gp_method
    gmr = GMRParameters()
    assert (gmr.lambda_R, gmr.lambda_E) == (PAPER["lambda_R"], PAPER["lambda_E"])


def test_a_scenario_takes_every_default_from_the_library_but_the_gp_method():
    scenario, library = _defaults(PolicyConfig), _defaults(UncertaintyAwareParameters)
    shared = set(scenario) & set(library)
    assert shared >= {*PAPER, "mean", "gp_method"}
    differing = {name for name in shared if scenario[name] != library[name]}
    assert differing == {"gp_method"}
    assert scenario["gp_method"] == "low_rank"  # what the bundled scenarios run
    assert (
        scenario["n_components"]
        == inspect.signature(GMRPolicy.fit).parameters["n_components"].default
        == 4
    )


def test_the_scenario_tables_are_the_library_classes():
    """Each table's defaults are its library class's (one home each): by being that class,
    or by reading its fields."""
    assert issubclass(PolicyConfig, UncertaintyAwareParameters)
    assert issubclass(SensorConfig, Tracker)
    assert {f.name: f.type for f in dataclasses.fields(Scenario)}["safety"] in (
        SafetyConfig,
        "SafetyConfig",
    )
    human, hand = HumanConfig(), HandImpedance()
    assert (human.stiffness, human.damping, human.mass) == (
        hand.stiffness,
        hand.damping,
        hand.mass,
    )
    np.testing.assert_array_equal(PerturbationConfig(start=1.0).force, ForcePulse(1.0, 0.1).force)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[sensor]\nlatency = -1.0", "sensor.latency: must be >= 0 s, got -1.0"),
        ("[sensor]\nloss_ramp = -1.0", "sensor.loss_ramp: must be >= 0 s, got -1.0"),
        (
            "[sensor]\ndropouts = [{start = 1.0, duration = 0.0}]",
            r"sensor.dropouts\[0\].duration: must be > 0 s, got 0.0",
        ),
        (
            "[sensor]\noutliers = [{time = -1.0, offset = [0, 0, 0]}]",
            r"sensor.outliers\[0\].time: must be >= 0 s, got -1.0",
        ),
        ("[safety]\ngain_filter_tau = -1.0", "safety.gain_filter_tau: must be >= 0 s"),
        (
            "[safety]\ntank_initial = 1.0",
            r"safety.tank_initial: must be in \[0, tank_capacity = 0.05\] J/kg, got 1.0",
        ),
        ("[[perturbations]]\nstart = -1.0", r"perturbations\[0\].start: must be >= 0 s"),
        ("[policy]\nnoise_variance = 0.0", "policy.noise_variance: must be > 0"),
        ("[human]\ndamping = -1.0", "human.damping: must be a finite number >= 0"),
    ],
)
def test_a_library_class_bound_names_the_file_and_the_key(tmp_path, text, message):
    """The bound is the library class's; the error is one line naming the file and key."""
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n")
    with pytest.raises(InputError, match=message) as excinfo:
        load_scenario(path)
    assert str(excinfo.value).startswith(f"{path}: ") and "\n" not in str(excinfo.value)
